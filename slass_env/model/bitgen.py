"""Generators for compiled code through numpy's ``ctypes`` interface, no unboxing.

A compiled kernel that draws random numbers gets a generator's *stream*, three addresses
numpy publishes for every bit generator in ``bit_generator.ctypes`` (its documented
interface for compiled code, the one numpy's "Extending via Numba" example draws with):
``state_address`` and the addresses of the ``next_uint64`` and ``next_double`` functions,
each called with the state. The kernels call those functions and nothing else: no state
layout is read or written, any bit generator works, and the draws are numpy's numbers,
leaving the generator exactly where numpy would. They do not take the
``np.random.Generator`` object: numba 0.68 keeps memory for every ``Generator`` object it
unboxes (a slow leak over many episodes, each with fresh generators), and unboxing costs
a few microseconds a call.

In compiled code :func:`open_stream` reads a stream from a table row, :func:`draw_uint64`
and :func:`draw_double` draw from it. :class:`Generators` keeps N generators together
with their streams (a ``uintp (N, 3)`` table for the kernels): the generators stay
referenced as long as the addresses are in use, and the table follows every replacement.
"""

from __future__ import annotations

import ctypes
from collections.abc import Iterable, Iterator, Sequence

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

#: columns of a stream table: the state's address, ``next_uint64``'s and ``next_double``'s
STATE, NEXT_UINT64, NEXT_DOUBLE = 0, 1, 2
_U64 = types.uint64


def _function_address(fn) -> int:
    return int(ctypes.cast(fn, ctypes.c_void_p).value)  # type: ignore[arg-type]  # a function's address: not NULL


def stream(rng: np.random.Generator) -> np.ndarray:
    """``rng``'s stream, ``uintp (3,)``: its state's address and those of its ``next_uint64``
    and ``next_double`` (``rng.bit_generator.ctypes``; valid while ``rng`` lives)."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"expected a numpy.random.Generator, got {type(rng).__name__}")
    c = rng.bit_generator.ctypes
    return np.array(
        [c.state_address, _function_address(c.next_uint64), _function_address(c.next_double)], dtype=np.uintp
    )


def _caller(return_type):
    """A compiled ``fn(state)`` for a C function ``return_type fn(void *)`` given by address."""

    @intrinsic
    def call(typingctx, fn_address, state_address):
        if not (isinstance(fn_address, types.Integer) and isinstance(state_address, types.Integer)):
            return None

        def codegen(context, builder, signature, args):
            void_p = ir.IntType(8).as_pointer()
            fnty = ir.FunctionType(context.get_value_type(return_type), [void_p])
            fn = builder.inttoptr(args[0], fnty.as_pointer())
            return builder.call(fn, [builder.inttoptr(args[1], void_p)])

        return return_type(fn_address, state_address), codegen

    return call


_call_uint64 = _caller(types.uint64)
_call_double = _caller(types.float64)


@njit(cache=True, inline="always")
def open_stream(streams: np.ndarray, n: int) -> tuple:  # pragma: no cover - compiled
    """Row ``n`` of a stream table as ``(state, next_uint64, next_double)`` (compiled code)."""
    return _U64(streams[n, STATE]), _U64(streams[n, NEXT_UINT64]), _U64(streams[n, NEXT_DOUBLE])


@njit(cache=True, inline="always")
def draw_uint64(st: tuple) -> int:  # pragma: no cover - compiled
    """The stream's next 64 random bits (``bit_generator.random_raw()`` for numpy's bit generators)."""
    return _call_uint64(st[1], st[0])


@njit(cache=True, inline="always")
def draw_double(st: tuple) -> float:  # pragma: no cover - compiled
    """The stream's next uniform double in [0, 1), as ``Generator.random()``."""
    return _call_double(st[2], st[0])


@njit(cache=True, inline="always")
def check_rows(streams: np.ndarray, rows: np.ndarray) -> None:  # pragma: no cover - compiled
    """``IndexError`` unless every row index is one of ``streams`` (as a list's, negatives from
    the end): compiled code does not check indices, and a stray one would read addresses
    out of bounds and call through whatever memory they point at."""
    n = streams.shape[0]
    for i in range(rows.shape[0]):
        if rows[i] < -n or rows[i] >= n:
            raise IndexError("generator index out of range")


class Generators(Sequence):
    """N generators and their streams (:attr:`streams`, ``uintp (N, 3)``, see :func:`stream`).

    Indexing and iteration give the generators; item assignment replaces one and its
    stream together. Pickles as the generators (the addresses are recomputed).
    """

    def __init__(self, rngs: Iterable[np.random.Generator]):
        self._rngs = list(rngs)
        self.streams = streams(self._rngs)

    def __getitem__(self, n):
        return self._rngs[n]

    def __setitem__(self, n: int, rng: np.random.Generator) -> None:
        self.streams[n] = stream(rng)
        self._rngs[n] = rng

    def __len__(self) -> int:
        return len(self._rngs)

    def __iter__(self) -> Iterator[np.random.Generator]:
        return iter(self._rngs)

    def __repr__(self) -> str:
        return f"Generators({self._rngs!r})"

    def __getstate__(self) -> dict:
        return {"rngs": self._rngs}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["rngs"])  # type: ignore[misc]  # unpickling: this class's own __init__


def streams(rngs: Sequence[np.random.Generator]) -> np.ndarray:
    """The ``uintp (N, 3)`` stream table of ``rngs`` (a :class:`Generators` gives its own)."""
    if isinstance(rngs, Generators):
        return rngs.streams
    table = np.empty((len(rngs), 3), dtype=np.uintp)
    for n, g in enumerate(rngs):
        table[n] = stream(g)
    return table
