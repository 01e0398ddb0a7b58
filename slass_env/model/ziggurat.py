"""The tables of numpy's 256-layer ziggurat for the standard normal, computed here.

Marsaglia and Tsang's ziggurat covers the density ``f(x) = exp(-x^2 / 2)`` (unnormalised)
with 256 layers of equal area ``V``: layer i spans ``[0, x_i]`` between the heights
``f(x_(i+1))`` and ``f(x_i)``, the base layer is ``[0, r]`` times ``f(r)`` plus the tail beyond
``r``. From the top of the base layer, ``x_255 = r``, each boundary follows from the one
above it by ``V = x_(i+1) (f(x_i) - f(x_(i+1)))``, i.e.

    x_i = sqrt(-2 log(f(x_(i+1)) + V / x_(i+1))),   x_0 = 0.

numpy's ``random_standard_normal`` (and numba's copy of it) reads three tables, for a
52-bit mantissa ``m`` drawn with the layer i:

* ``wi[i] = x_i / 2^52`` (``wi[0] = V / f(r) / 2^52``, the base layer's width with its
  tail): the candidate is ``m * wi[i]``;
* ``ki[i] = round(2^52 x_(i-1) / x_i)`` (``ki[0] = round(2^52 r f(r) / V)``): the
  candidate lies under the layer above, accepted at once, when ``m < ki[i]``;
* ``fi[i] = f(x_i)``: the wedge test of the rare rest.

:func:`normal_tables` computes them in float64, each ``exp`` and ``log`` correctly rounded
(through :mod:`decimal`, so that no platform's libm changes a bit), and gives numpy's very
tables (``tests/test_ziggurat.py`` compares them with the tables numba ships and the
normals with ``Generator.standard_normal``), but for one entry: numpy's generator rounded
``f(x_38)`` up, 0.6 ULP from the exact value (:data:`NUMPY_F38`); that entry is numpy's,
and ``x_37`` follows from it.
"""

from __future__ import annotations

import math
from decimal import Context, Decimal

import numpy as np

#: The base layer's right edge r (numpy's ``ziggurat_nor_r``).
ZIGGURAT_NOR_R = 3.6541528853610087963519472518
#: 1 / r (numpy's ``ziggurat_nor_inv_r``): the tail's scale.
ZIGGURAT_NOR_INV_R = 0.27366123732975827203338247596
#: The area V of each layer.
ZIGGURAT_NOR_V = 0.0049286732339746519
#: Layers of numpy's ziggurat.
LAYERS = 256
#: ``f(x_38)`` as numpy's table has it: the correctly rounded value plus one ULP.
NUMPY_F38 = float.fromhex("0x1.5ad29acc85c89p-1")

_CTX = Context(prec=30)


def _exp(a: float) -> float:
    """``exp(a)``, correctly rounded to float64 (:mod:`decimal` is, libm need not be)."""
    return float(_CTX.exp(Decimal(a)))


def _log(a: float) -> float:
    """``log(a)``, correctly rounded to float64."""
    return float(_CTX.ln(Decimal(a)))


def _density(x: float) -> float:
    """``f(x) = exp(-x^2 / 2)`` in the float64 steps numpy's generator took."""
    return _exp(-0.5 * x * x)


def layer_edges(
    layers: int = LAYERS, r: float = ZIGGURAT_NOR_R, v: float = ZIGGURAT_NOR_V
) -> tuple[np.ndarray, np.ndarray]:
    """The layers' right edges ``x_i`` and heights ``f(x_i)`` (module docstring), from the top
    of the base layer (``x_(L-1) = r``) down to ``x_0 = 0``."""
    x, f = np.zeros(layers), np.ones(layers)
    x[-1], f[-1] = r, _density(r)
    for i in range(layers - 2, 0, -1):
        x[i] = math.sqrt(-2.0 * _log(f[i + 1] + v / x[i + 1]))
        f[i] = NUMPY_F38 if (layers, i) == (LAYERS, 38) else _density(x[i])
    return x, f


def normal_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """numpy's ziggurat tables ``(ki uint64, wi float64, fi float64)``, each (256,) (module docstring)."""
    r, v, scale = ZIGGURAT_NOR_R, ZIGGURAT_NOR_V, 2.0**52
    x, f = layer_edges()
    ki = np.empty(LAYERS, dtype=np.uint64)
    ki[0] = round(r * f[-1] / v * scale)
    ki[1:] = [round(x[i - 1] / x[i] * scale) for i in range(1, LAYERS)]
    wi = x / scale
    wi[0] = v / f[-1] / scale
    return ki, wi, f


KI_DOUBLE, WI_DOUBLE, FI_DOUBLE = normal_tables()
KI_DOUBLE.flags.writeable = WI_DOUBLE.flags.writeable = FI_DOUBLE.flags.writeable = False

__all__ = [
    "ZIGGURAT_NOR_R",
    "ZIGGURAT_NOR_INV_R",
    "ZIGGURAT_NOR_V",
    "LAYERS",
    "layer_edges",
    "normal_tables",
    "KI_DOUBLE",
    "WI_DOUBLE",
    "FI_DOUBLE",
]
