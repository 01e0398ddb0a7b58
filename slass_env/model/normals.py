"""Standard normals drawn in compiled code: numpy's very numbers, twice as fast as numba's.

:func:`standard_normals` fills an array with what ``rng.standard_normal(out.shape)`` would
give (and leaves ``rng`` where numpy leaves it); :func:`normals_batch` does it for many
envs' generators in one call (a :class:`~slass_env.model.bitgen.Generators` table). The world's
control errors and range noise and the filters' prediction (``slass_env.belief.kernels``)
draw with them; the numpy twins are in ``slass_env.belief.kernels_numpy`` and
``tests/test_kernels.py`` compares both with numpy for several bit generators.

The algorithm is numpy's ``random_standard_normal`` (the 256-layer ziggurat, its tables
computed in :mod:`~slass_env.model.ziggurat`), on the bit generator's own ``next_uint64``
and ``next_double``, called through its stream (:mod:`~slass_env.model.bitgen`: the
compiled code never unboxes a ``Generator``): no state is read or written besides
through them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from .bitgen import check_rows, draw_double, draw_uint64, open_stream, stream, streams
from .bits import SIGN_BIT, as_float, as_int
from .ziggurat import FI_DOUBLE, KI_DOUBLE, WI_DOUBLE, ZIGGURAT_NOR_INV_R, ZIGGURAT_NOR_R

#: The ziggurat's acceptance bounds ``ki`` as int64 (every one below 2**53): ``rabs`` is
#: an int64, and an int64 against a uint64 compares as two floats in numba (two conversions,
#: the unsigned one a sequence of instructions on this CPU): the same outcome, about 15 %
#: less a normal.
KI = KI_DOUBLE.astype(np.int64)
WI, FI = np.array(WI_DOUBLE), np.array(FI_DOUBLE)


@njit(cache=True, error_model="numpy", inline="always")
def _zig_layer(r: int) -> tuple[int, int, float]:  # pragma: no cover
    """A 64-bit draw as the ziggurat reads it: ``(layer, |mantissa|, candidate)``; the
    candidate's sign is the random sign bit put into its sign bit (what numpy's
    ``-x``/``x`` gives, -0.0 included), not a branch on it: that mispredicted branch made
    half the cost of numba's version."""
    idx = r & 0xFF
    r >>= 8
    rabs = (r >> 1) & 0x000FFFFFFFFFFFFF
    sign = np.int64(r & 0x1) * SIGN_BIT
    return idx, rabs, as_float(as_int(rabs * WI[idx]) ^ sign)  # type: ignore[call-arg]  # numba intrinsics


@njit(cache=True, error_model="numpy")
def _zig_slow(st: tuple, idx: int, rabs: int, x: float) -> float:  # pragma: no cover
    """The ziggurat's rare branch (about 1 draw in 70), out of line: the tail beyond r
    (layer 0) or the wedge test of layer ``idx``, and fresh draws until one is accepted;
    exactly numpy's steps."""
    while True:
        if idx == 0:
            while True:
                xx = -ZIGGURAT_NOR_INV_R * np.log1p(-draw_double(st))
                yy = -np.log1p(-draw_double(st))
                if yy + yy > xx * xx:
                    break
            return -(ZIGGURAT_NOR_R + xx) if (rabs >> 8) & 0x1 else ZIGGURAT_NOR_R + xx
        if (FI[idx - 1] - FI[idx]) * draw_double(st) + FI[idx] < np.exp(-0.5 * x * x):
            return x
        idx, rabs, x = _zig_layer(draw_uint64(st))
        if rabs < KI[idx]:
            return x


@njit(cache=True, error_model="numpy", inline="always")
def _standard_normal(st: tuple) -> float:  # pragma: no cover
    """One ``Generator.standard_normal()`` from an open stream (:mod:`~slass_env.model.bitgen`):
    numpy's ziggurat (``random_standard_normal``), the same 64-bit draws and the same
    numbers; the fast path inline, the rest in :func:`_zig_slow`."""
    idx, rabs, x = _zig_layer(draw_uint64(st))
    if rabs < KI[idx]:
        return x
    return _zig_slow(st, idx, rabs, x)


@njit(cache=True, error_model="numpy")
def _standard_normals(streams: np.ndarray, n: int, out: np.ndarray) -> None:  # pragma: no cover
    """``out (L,)`` = the next L standard normals of row ``n``'s stream."""
    st = open_stream(streams, n)
    for i in range(out.shape[0]):
        out[i] = _standard_normal(st)


@njit(cache=True, error_model="numpy")
def _normals_batch(streams: np.ndarray, envs: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    check_rows(streams, envs)
    if out.shape[0] < envs.shape[0]:
        raise IndexError("fewer output rows than envs")
    for j in range(envs.shape[0]):
        _standard_normals(streams, envs[j], out[j])


def _c_contiguous(out: np.ndarray, name: str) -> None:
    if not (isinstance(out, np.ndarray) and out.dtype == np.float64 and out.flags.c_contiguous and out.flags.writeable):
        raise ValueError(f"{name}: out must be a writeable C-contiguous float64 array")


def standard_normals(rng: np.random.Generator, out: np.ndarray) -> None:
    """``out[...] = rng.standard_normal(out.shape)`` (C order; ``out`` a writeable
    C-contiguous float64 array, else ``ValueError``): the very numbers and generator state
    numpy leaves, see :func:`_standard_normal`. The kernel sees ``out`` flat, so that one
    compiled specialisation serves every shape."""
    _c_contiguous(out, "standard_normals")
    _standard_normals(stream(rng)[None], 0, out.reshape(-1))


def normals_batch(rngs: Sequence[np.random.Generator], envs: Sequence[int] | np.ndarray, out: np.ndarray) -> None:
    """``out[j] = rngs[envs[j]].standard_normal(out[j].shape)`` for every j, in one compiled
    call (``rngs`` best a :class:`~slass_env.model.bitgen.Generators`, whose streams are kept;
    ``out`` as for :func:`standard_normals`, seen as rows: one specialisation for every shape)."""
    _c_contiguous(out, "normals_batch")
    _normals_batch(streams(rngs), np.asarray(envs, dtype=np.intp), out.reshape(out.shape[0], math.prod(out.shape[1:])))
