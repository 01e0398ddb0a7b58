"""Standard normals drawn in compiled code: numpy's very numbers, twice as fast as numba's.

:func:`standard_normals` fills an array with what ``rng.standard_normal(out.shape)`` would
give (and leaves ``rng`` where numpy leaves it); :func:`normals_batch` does it for many
envs' generators in one call (a :class:`~slass_env.model.bitgen.Generators` table). The world's
control errors and range noise and the filters' prediction (``slass_env.belief.kernels``)
draw with them; the numpy twins are in ``slass_env.belief.kernels_numpy`` and
``tests/test_kernels.py`` compares both with numpy for several bit generators.

The algorithm is numpy's ``random_standard_normal`` (the 256-layer ziggurat) as numba has
it (``numba.np.random.distributions``), on the bit generator's own ``next_uint64`` and
``next_double``, called through its ``bitgen_t`` address (:mod:`~slass_env.model.bitgen`:
the compiled code never unboxes a ``Generator``): no state is read or written besides
through them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit
from numba.np.random._constants import fi_double, ki_double, wi_double, ziggurat_nor_inv_r, ziggurat_nor_r

from .bitgen import (
    addresses,
    check_rows,
    close_stream,
    draw_double,
    draw_uint64,
    is_pcg64,
    open_pcg64,
    open_stream,
    stream_address,
)
from .bits import SIGN_BIT, as_float, as_int

#: The ziggurat's acceptance bounds ``ki_double`` as int64 (every one below 2**53): ``rabs`` is
#: an int64, and an int64 against a uint64 compares as two floats in numba (two conversions,
#: the unsigned one a sequence of instructions on this CPU): the same outcome, about 15 %
#: less a normal.
KI = ki_double.astype(np.int64)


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
    return idx, rabs, as_float(as_int(rabs * wi_double[idx]) ^ sign)


@njit(cache=True, error_model="numpy")
def _zig_slow(st: tuple, idx: int, rabs: int, x: float) -> tuple:  # pragma: no cover
    """The ziggurat's rare branch (about 1 draw in 70), out of line: the tail beyond r
    (layer 0) or the wedge test of layer ``idx``, and fresh draws until one is accepted;
    exactly numpy's (and numba's) steps. Returns (the normal, the stream after it)."""
    while True:
        if idx == 0:
            while True:
                u, st = draw_double(st)
                xx = -ziggurat_nor_inv_r * np.log1p(-u)
                u, st = draw_double(st)
                yy = -np.log1p(-u)
                if yy + yy > xx * xx:
                    break
            return (-(ziggurat_nor_r + xx) if (rabs >> 8) & 0x1 else ziggurat_nor_r + xx), st
        u, st = draw_double(st)
        if (fi_double[idx - 1] - fi_double[idx]) * u + fi_double[idx] < np.exp(-0.5 * x * x):
            return x, st
        r, st = draw_uint64(st)
        idx, rabs, x = _zig_layer(r)
        if rabs < KI[idx]:
            return x, st


@njit(cache=True, error_model="numpy", inline="always")
def _standard_normal(st: tuple) -> tuple:  # pragma: no cover
    """One ``Generator.standard_normal()`` from an open stream (:mod:`~slass_env.model.bitgen`):
    numpy's ziggurat (``random_standard_normal``, as numba's ``Generator.standard_normal``
    has it), the same 64-bit draws and the same numbers; the fast path inline, the rest in
    :func:`_zig_slow`. Returns (the normal, the stream after it)."""
    r, st = draw_uint64(st)
    idx, rabs, x = _zig_layer(r)
    if rabs < KI[idx]:
        return x, st
    return _zig_slow(st, idx, rabs, x)


@njit(cache=True, error_model="numpy", inline="always")
def _fill(st: tuple, flat: np.ndarray) -> tuple:  # pragma: no cover
    for i in range(flat.shape[0]):
        flat[i], st = _standard_normal(st)
    return st


@njit(cache=True, error_model="numpy")
def _standard_normals(stream: int, out: np.ndarray) -> None:  # pragma: no cover
    flat = out.reshape(-1)
    if is_pcg64(stream):  # the loop compiled for the inline PCG64 stream: no branch on the path a draw
        close_stream(_fill(open_pcg64(stream), flat))
    else:
        close_stream(_fill(open_stream(stream), flat))


@njit(cache=True, error_model="numpy")
def _normals_batch(streams: np.ndarray, envs: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    check_rows(streams, envs)
    if out.shape[0] < envs.shape[0]:
        raise IndexError("fewer output rows than envs")
    for j in range(envs.shape[0]):
        _standard_normals(streams[envs[j]], out[j])


def standard_normals(rng: np.random.Generator, out: np.ndarray) -> None:
    """``out[...] = rng.standard_normal(out.shape)`` (C order of a C-contiguous ``out``): the
    very numbers and generator state numpy leaves, see :func:`_standard_normal`."""
    _standard_normals(stream_address(rng), out)


def normals_batch(rngs: Sequence[np.random.Generator], envs: np.ndarray, out: np.ndarray) -> None:
    """``out[j] = rngs[envs[j]].standard_normal(out[j].shape)`` for every j, in one compiled
    call (``rngs`` best a :class:`~slass_env.model.bitgen.Generators`, whose addresses are kept)."""
    _normals_batch(addresses(rngs), np.asarray(envs, dtype=np.intp), out)
