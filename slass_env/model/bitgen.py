"""Generators for compiled code by address: numpy's ``bitgen_t`` interface, no unboxing.

A compiled kernel that draws random numbers gets the address of a generator's
``bitgen_t`` struct (numpy's C interface of every bit generator: the state pointer and
its ``next_uint64`` / ``next_uint32`` / ``next_double`` functions, published as
``bit_generator.ctypes.bit_generator``), not the ``np.random.Generator`` object. Two
reasons: numba 0.68 keeps memory for every ``Generator`` object it unboxes (a slow leak
over many episodes, each with fresh generators), and unboxing costs a few microseconds a
call. The draws are numpy's numbers and leave the generator exactly where numpy would.

A kernel opens a generator's stream, draws from it (:func:`draw_uint64`,
:func:`draw_double`) and closes it (:func:`close_stream`). A stream address carries the
path in its low bit (:func:`is_pcg64`), and the kernel opens the stream accordingly, each
kind a tuple of its own type for which the draws compile without a branch on the path:
:func:`open_stream` draws through the generator's ``bitgen_t`` functions (any bit
generator); for numpy's default bit generator, ``PCG64``, :func:`open_pcg64` holds the
128-bit LCG state in registers and steps it inline (numpy's ``pcg64_next64``: state =
state * M + inc, output XSL-RR; as two interleaved chains, see :func:`_pcg_step`),
writing the state back at the close: half the cost of a call through the function
pointer, no memory round trip per draw (``bitgen_t`` structs are pointer-aligned, so the
low bit is free). The inline path is checked against numpy once per process
(:func:`pcg64_inline_ok`); if it ever disagrees (a numpy built without 128-bit integers
lays the state out differently), every generator takes the function pointers.

:class:`Generators` keeps N generators together with their stream addresses (an
``uintp`` array for the kernels): the generators stay referenced as long as the
addresses are in use, and the addresses follow every replacement.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core.extending import intrinsic, overload

#: positions of the function pointers in numpy's ``bitgen_t`` (after ``void *state``)
_NEXT_UINT64, _NEXT_DOUBLE = 1, 3
#: PCG64's 128-bit LCG multiplier (numpy's ``PCG_DEFAULT_MULTIPLIER_128``)
PCG64_MULTIPLIER = 0x2360ED051FC65DA44385DF649FCCF645
_I64, _I128 = ir.IntType(64), ir.IntType(128)
_U64 = types.uint64


def address(rng: np.random.Generator) -> int:
    """The address of ``rng``'s ``bitgen_t`` (valid while ``rng`` lives)."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"expected a numpy.random.Generator, got {type(rng).__name__}")
    return int(rng.bit_generator.ctypes.bit_generator.value)


def _binding(field: int, return_type):
    """A compiled ``bitgen->field(bitgen->state)`` for a ``bitgen_t`` address (an integer)."""

    @intrinsic
    def bind(typingctx, bitgen_address):
        if not isinstance(bitgen_address, types.Integer):
            return None

        def codegen(context, builder, signature, args):
            void_p = ir.IntType(8).as_pointer()
            table = builder.inttoptr(args[0], void_p.as_pointer())  # bitgen_t as void *[5]
            state = builder.load(table)
            slot = builder.load(builder.gep(table, [ir.Constant(ir.IntType(64), field)]))
            fnty = ir.FunctionType(context.get_value_type(return_type), [void_p])
            return builder.call(builder.bitcast(slot, fnty.as_pointer()), [state])

        return return_type(bitgen_address), codegen

    return bind


#: ``next_uint64(address)``: the bit generator's next 64 random bits (compiled code only)
next_uint64 = _binding(_NEXT_UINT64, types.uint64)
#: ``next_double(address)``: its next uniform double in [0, 1), as ``Generator.random()``
next_double = _binding(_NEXT_DOUBLE, types.float64)


def _pcg_words(builder, bitgen):
    """``uint64 *`` to the ``pcg64_random_t`` behind a PCG64 ``bitgen_t`` address (untagged):
    bitgen->state is a ``pcg64_state *`` whose first field points to {state, inc}, each a
    little-endian 128-bit integer (low word first)."""
    void_pp = ir.IntType(8).as_pointer().as_pointer()
    state = builder.load(builder.inttoptr(bitgen, void_pp))
    return builder.bitcast(builder.load(builder.bitcast(state, void_pp)), _I64.as_pointer())


@intrinsic
def _pcg_load(typingctx, bitgen):
    """(state_hi, state_lo, inc_hi, inc_lo) of a PCG64 ``bitgen_t`` address."""
    ret = types.UniTuple(_U64, 4)

    def codegen(context, builder, signature, args):
        words = _pcg_words(builder, args[0])
        vals = [builder.load(builder.gep(words, [ir.Constant(_I64, i)])) for i in (1, 0, 3, 2)]
        return context.make_tuple(builder, ret, vals)

    return ret(bitgen), codegen


@intrinsic
def _pcg_store(typingctx, bitgen, hi, lo):
    """Write the state (hi, lo) back into a PCG64 ``bitgen_t`` address."""

    def codegen(context, builder, signature, args):
        words = _pcg_words(builder, args[0])
        builder.store(args[2], builder.gep(words, [ir.Constant(_I64, 0)]))
        builder.store(args[1], builder.gep(words, [ir.Constant(_I64, 1)]))
        return context.get_dummy_value()

    return types.void(bitgen, hi, lo), codegen


def _wide(builder, hi, lo):
    return builder.or_(builder.shl(builder.zext(hi, _I128), ir.Constant(_I128, 64)), builder.zext(lo, _I128))


def _split(builder, x):
    return [builder.trunc(builder.lshr(x, ir.Constant(_I128, 64)), _I64), builder.trunc(x, _I64)]


@intrinsic
def _pcg_open(typingctx, hi, lo, inc_hi, inc_lo):
    """From state s and increment c: (s', c2) = (M s + c, (M + 1) c), for :func:`_pcg_step`."""
    ret = types.UniTuple(_U64, 4)

    def codegen(context, builder, signature, args):
        s, inc = _wide(builder, *args[:2]), _wide(builder, *args[2:])
        mult = ir.Constant(_I128, PCG64_MULTIPLIER)
        nxt = builder.add(builder.mul(s, mult), inc)
        c2 = builder.mul(builder.add(mult, ir.Constant(_I128, 1)), inc)
        return context.make_tuple(builder, ret, _split(builder, nxt) + _split(builder, c2))

    return ret(hi, lo, inc_hi, inc_lo), codegen


@intrinsic
def _pcg_step(typingctx, a_hi, a_lo, b_hi, b_lo, c2_hi, c2_lo):
    """One draw of two interleaved LCG chains: with a = s_i and b = s_(i+1), the output is
    numpy's XSL-RR of b and the new pair is (b, M^2 a + c2) = (s_(i+1), s_(i+2)): the next
    state never waits for the previous multiply (half the dependency chain of one chain)."""
    ret = types.UniTuple(_U64, 3)

    def codegen(context, builder, signature, args):
        a, c2 = _wide(builder, *args[:2]), _wide(builder, *args[4:])
        ahead = builder.add(builder.mul(a, ir.Constant(_I128, PCG64_MULTIPLIER**2 % 2**128)), c2)
        new_hi, new_lo = _split(builder, ahead)
        b_hi, b_lo = args[2], args[3]
        x = builder.xor(b_hi, b_lo)
        rot = builder.lshr(b_hi, ir.Constant(_I64, 58))
        left = builder.and_(builder.sub(ir.Constant(_I64, 64), rot), ir.Constant(_I64, 63))
        out = builder.or_(builder.lshr(x, rot), builder.shl(x, left))
        return context.make_tuple(builder, ret, [out, new_hi, new_lo])

    return ret(a_hi, a_lo, b_hi, b_lo, c2_hi, c2_lo), codegen


@njit(cache=True, inline="always")
def open_stream(stream: int) -> tuple:  # pragma: no cover - compiled
    """A stream ``(address,)`` that draws through the generator's ``bitgen_t`` functions: any
    bit generator (the PCG64 bit of a stream address is ignored; :func:`open_pcg64` is that
    path inline)."""
    return (_U64(stream) & ~_U64(1),)


@njit(cache=True, inline="always")
def open_pcg64(stream: int) -> tuple:  # pragma: no cover - compiled
    """An inline PCG64 stream (address, a_hi, a_lo, b_hi, b_lo, c2_hi, c2_lo) for a stream
    address with the PCG64 bit set (:func:`is_pcg64`; the caller checks): the state a, the
    next state b and the two-step increment c2 in registers, a tuple of another type than
    :func:`open_stream`'s, so that the draws below compile for it without a branch on the
    path (a loop of draws keeps more of the state in registers: about 10 % less a normal)."""
    addr = _U64(stream) & ~_U64(1)
    hi, lo, inc_hi, inc_lo = _pcg_load(addr)
    b_hi, b_lo, c2_hi, c2_lo = _pcg_open(hi, lo, inc_hi, inc_lo)
    return addr, hi, lo, b_hi, b_lo, c2_hi, c2_lo


@njit(cache=True, inline="always")
def is_pcg64(stream: int) -> bool:  # pragma: no cover - compiled
    """Whether a stream address takes the inline PCG64 path (:func:`open_pcg64`)."""
    return (_U64(stream) & _U64(1)) != _U64(0)


def _is_pcg64_stream(st) -> bool:
    """Typing: :func:`open_pcg64`'s stream (seven uint64) rather than :func:`open_stream`'s (one)."""
    return isinstance(st, types.UniTuple) and st.count == 7


def draw_uint64(st: tuple) -> tuple:
    """(next 64 random bits, the stream after them) (compiled code only)."""
    raise NotImplementedError("compiled code only")


@overload(draw_uint64, inline="always")
def _draw_uint64(st):  # pragma: no cover - compiled
    if _is_pcg64_stream(st):

        def pcg(st):
            addr, a_hi, a_lo, b_hi, b_lo, c2_hi, c2_lo = st
            out, n_hi, n_lo = _pcg_step(a_hi, a_lo, b_hi, b_lo, c2_hi, c2_lo)
            return out, (addr, b_hi, b_lo, n_hi, n_lo, c2_hi, c2_lo)

        return pcg

    def function_pointer(st):
        return next_uint64(st[0]), st

    return function_pointer


@njit(cache=True, inline="always")
def _unit_double(r):  # pragma: no cover - compiled
    """numpy's uniform double in [0, 1) from 64 random bits (its ``next_double``: the top 53 bits)."""
    return float(r >> _U64(11)) * (1.0 / 9007199254740992.0)


def draw_double(st: tuple) -> tuple:
    """(next uniform double in [0, 1), as ``Generator.random()``, the stream after it) (compiled code only)."""
    raise NotImplementedError("compiled code only")


@overload(draw_double, inline="always")
def _draw_double(st):  # pragma: no cover - compiled
    if _is_pcg64_stream(st):

        def pcg(st):
            r, st = draw_uint64(st)
            return _unit_double(r), st

        return pcg

    def function_pointer(st):
        return next_double(st[0]), st

    return function_pointer


def close_stream(st: tuple) -> None:
    """Write an inline stream's state back into its generator (compiled code only)."""
    raise NotImplementedError("compiled code only")


@overload(close_stream, inline="always")
def _close_stream(st):  # pragma: no cover - compiled
    if _is_pcg64_stream(st):

        def pcg(st):
            _pcg_store(st[0], st[1], st[2])

        return pcg

    def function_pointer(st):  # the bit generator keeps its own state
        pass

    return function_pointer


@njit(cache=True, inline="always")
def check_rows(streams: np.ndarray, rows: np.ndarray) -> None:  # pragma: no cover - compiled
    """``IndexError`` unless every row index is one of ``streams`` (as a list's, negatives from
    the end): compiled code does not check indices, and a stray one would read an address
    out of bounds and draw through (and write back into) whatever memory it points at."""
    n = streams.shape[0]
    for i in range(rows.shape[0]):
        if rows[i] < -n or rows[i] >= n:
            raise IndexError("generator index out of range")


@njit(cache=True)
def _check_draws(stream: int, out: np.ndarray, doubles: np.ndarray) -> None:  # pragma: no cover - compiled
    st = open_pcg64(stream)
    for i in range(out.shape[0]):
        out[i], st = draw_uint64(st)
    for i in range(doubles.shape[0]):
        doubles[i], st = draw_double(st)
    close_stream(st)


_PCG64_INLINE: bool | None = None


def pcg64_inline_ok() -> bool:
    """Whether the inline PCG64 path draws numpy's numbers here (checked once per process)."""
    global _PCG64_INLINE
    if _PCG64_INLINE is None:
        got, ref = np.random.Generator(np.random.PCG64(20261217)), np.random.Generator(np.random.PCG64(20261217))
        raw, doubles = np.empty(64, dtype=np.uint64), np.empty(64)
        _check_draws(address(got) | 1, raw, doubles)
        _PCG64_INLINE = bool(
            np.array_equal(raw, ref.bit_generator.random_raw(64))
            and np.array_equal(doubles, ref.random(64))
            and got.bit_generator.state == ref.bit_generator.state
        )
    return _PCG64_INLINE


def stream_address(rng: np.random.Generator) -> int:
    """``rng``'s address for the kernels: its ``bitgen_t``, the low bit set when the inline PCG64 path serves it."""
    a = address(rng)
    return a | 1 if type(rng.bit_generator) is np.random.PCG64 and pcg64_inline_ok() else a


class Generators(Sequence):
    """N generators and their stream addresses (:attr:`addresses`, ``uintp (N,)``, see :func:`stream_address`).

    Indexing and iteration give the generators; item assignment replaces one and its
    address together. Pickles as the generators (the addresses are recomputed).
    """

    def __init__(self, rngs: Iterable[np.random.Generator]):
        self._rngs = list(rngs)
        self.addresses = np.array([stream_address(g) for g in self._rngs], dtype=np.uintp)

    def __getitem__(self, n):
        return self._rngs[n]

    def __setitem__(self, n: int, rng: np.random.Generator) -> None:
        self.addresses[n] = stream_address(rng)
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
        self.__init__(state["rngs"])


def addresses(rngs: Sequence[np.random.Generator]) -> np.ndarray:
    """The ``uintp`` stream addresses of ``rngs`` (a :class:`Generators` gives its own array)."""
    if isinstance(rngs, Generators):
        return rngs.addresses
    return np.array([stream_address(g) for g in rngs], dtype=np.uintp)
