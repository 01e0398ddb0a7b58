"""The ziggurat's tables computed by the project (slass_env.model.ziggurat) are numpy's: the
layers have the equal areas they are built on, the tables equal the copy numba ships, and
the normals drawn with them are ``Generator.standard_normal``'s (tests/test_kernels.py
draws 10^6 of them for several bit generators)."""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest

from slass_env.belief import kernels
from slass_env.model import ziggurat


def test_layers_have_equal_areas():
    """Each layer's rectangle, x_(i+1) (f(x_i) - f(x_(i+1))), and the base layer with its tail,
    r f(r) + the integral of f beyond r, are the same area V."""
    x, f = ziggurat.layer_edges()
    assert x[0] == 0.0 and f[0] == 1.0 and x[-1] == ziggurat.ZIGGURAT_NOR_R
    assert np.all(np.diff(x) > 0) and np.all(np.diff(f) < 0)
    areas = x[1:] * (f[:-1] - f[1:])
    np.testing.assert_allclose(areas, ziggurat.ZIGGURAT_NOR_V, rtol=1e-11)
    r = ziggurat.ZIGGURAT_NOR_R
    base = r * math.exp(-0.5 * r * r) + math.sqrt(math.pi / 2) * math.erfc(r / math.sqrt(2))
    assert base == pytest.approx(ziggurat.ZIGGURAT_NOR_V, rel=1e-12)
    assert ziggurat.ZIGGURAT_NOR_INV_R == 1.0 / r


def test_tables_are_the_ones_numba_ships():
    """Bit for bit the tables numba copied from numpy's C source (numba keeps them in a
    private module: read here only, to check, and skipped if it moves)."""
    try:
        shipped = importlib.import_module("numba.np.random._constants")
    except ImportError:
        pytest.skip("numba no longer ships numpy's ziggurat tables there")
    ki, wi, fi = ziggurat.normal_tables()
    assert ki.dtype == np.uint64 and ki.shape == wi.shape == fi.shape == (256,)
    np.testing.assert_array_equal(ki, shipped.ki_double)
    np.testing.assert_array_equal(wi, shipped.wi_double)
    np.testing.assert_array_equal(fi, shipped.fi_double)
    assert ziggurat.ZIGGURAT_NOR_R == shipped.ziggurat_nor_r
    assert ziggurat.ZIGGURAT_NOR_INV_R == shipped.ziggurat_nor_inv_r


def test_every_layer_and_the_tail_draw_numpys_normals():
    """Draws that fall in every one of the 256 layers, their wedges and the tail (layer 0)
    give numpy's numbers: the slow path reads fi and the tail constants, the fast path ki and wi."""
    bits = np.random.default_rng(99).bit_generator.random_raw(300_000)  # the draws' 64-bit words
    assert len(np.unique(bits & np.uint64(0xFF))) == 256  # every layer is drawn
    got, ref = np.empty(300_000), np.empty(300_000)
    a, b = np.random.default_rng(99), np.random.default_rng(99)
    kernels.standard_normals(a, got)
    ref[:] = b.standard_normal(300_000)
    np.testing.assert_array_equal(got, ref)
    assert np.sum(np.abs(ref) > ziggurat.ZIGGURAT_NOR_R) > 10  # the tail was drawn
    assert a.bit_generator.state == b.bit_generator.state
