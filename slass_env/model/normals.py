"""Standard normals drawn in compiled code: numpy's very numbers, twice as fast as numba's.

:func:`standard_normals` fills an array with what ``rng.standard_normal(out.shape)`` would
give (and leaves ``rng`` where numpy leaves it); :func:`normals_batch` does it for many
envs' generators in one call (a ``numba.typed.List``, :func:`generator_list`). The world's
control errors and range noise and the filters' prediction (``slass_env.belief.kernels``)
draw with them; the numpy twins are in ``slass_env.belief.kernels_numpy`` and
``tests/test_kernels.py`` compares both with numpy for several bit generators.

The algorithm is numpy's ``random_standard_normal`` (the 256-layer ziggurat) as numba has
it (``numba.np.random.distributions``), on the bit generator's own ``next_uint64`` and
``next_double`` (numba's bindings of the generator's public ``ctypes`` interface): no
state is read or written besides through them.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numba import njit, typed
from numba.np.random._constants import fi_double, ki_double, wi_double, ziggurat_nor_inv_r, ziggurat_nor_r
from numba.np.random.generator_core import next_double, next_uint64

#: From this many envs on, the generators go to the kernels as one ``numba.typed.List``
#: (one call for the batch; building it costs ~14 us a generator, and ~1 s of compilation
#: once per process); below, one call per env.
TYPED_LIST_MIN_ENVS = 8


@njit(cache=True, error_model="numpy", inline="always")
def _zig_layer(r: int) -> tuple[int, int, float]:  # pragma: no cover
    """A 64-bit draw as the ziggurat reads it: ``(layer, |mantissa|, candidate)``; the
    candidate's sign is a multiply by +-1 (exact, -0.0 included), not a branch on the
    random sign bit: that mispredicted branch made half the cost of numba's version."""
    idx = r & 0xFF
    r >>= 8
    rabs = (r >> 1) & 0x000FFFFFFFFFFFFF
    return idx, rabs, (1.0 - 2.0 * (r & 0x1)) * (rabs * wi_double[idx])


@njit(cache=True, error_model="numpy")
def _zig_slow(bitgen, idx: int, rabs: int, x: float) -> float:  # pragma: no cover
    """The ziggurat's rare branch (about 1 draw in 70), out of line: the tail beyond r
    (layer 0) or the wedge test of layer ``idx``, and fresh draws until one is accepted;
    exactly numpy's (and numba's) steps."""
    while True:
        if idx == 0:
            while True:
                xx = -ziggurat_nor_inv_r * np.log1p(-next_double(bitgen))
                yy = -np.log1p(-next_double(bitgen))
                if yy + yy > xx * xx:
                    break
            return -(ziggurat_nor_r + xx) if (rabs >> 8) & 0x1 else ziggurat_nor_r + xx
        if (fi_double[idx - 1] - fi_double[idx]) * next_double(bitgen) + fi_double[idx] < np.exp(-0.5 * x * x):
            return x
        idx, rabs, x = _zig_layer(next_uint64(bitgen))
        if rabs < ki_double[idx]:
            return x


@njit(cache=True, error_model="numpy", inline="always")
def _standard_normal(bitgen) -> float:  # pragma: no cover
    """One ``Generator.standard_normal()`` from ``rng.bit_generator``: numpy's ziggurat
    (``random_standard_normal``, as numba's ``Generator.standard_normal`` has it), the same
    64-bit draws and the same numbers; the fast path inline, the rest in :func:`_zig_slow`."""
    idx, rabs, x = _zig_layer(next_uint64(bitgen))
    if rabs < ki_double[idx]:
        return x
    return _zig_slow(bitgen, idx, rabs, x)


@njit(cache=True, error_model="numpy")
def standard_normals(rng: np.random.Generator, out: np.ndarray) -> None:  # pragma: no cover
    """``out[...] = rng.standard_normal(out.shape)`` (C order of a C-contiguous ``out``): the
    very numbers and generator state numpy leaves, see :func:`_standard_normal`."""
    flat = out.reshape(-1)
    bitgen = rng.bit_generator
    for i in range(flat.shape[0]):
        flat[i] = _standard_normal(bitgen)


@njit(cache=True, error_model="numpy")
def normals_batch(rngs: typed.List, envs: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """``out[j] = rngs[envs[j]].standard_normal(out[j].shape)`` for every j (one call for the batch)."""
    for j in range(envs.shape[0]):
        standard_normals(rngs[envs[j]], out[j])


def generator_list(rngs: Iterable[np.random.Generator]) -> typed.List:
    """The generators as one ``numba.typed.List``, for :func:`normals_batch` and the filters'
    batch kernels (its items are the very generators: the kernels' draws advance them)."""
    return typed.List(rngs)
