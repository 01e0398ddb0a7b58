"""Generators for compiled code by address: numpy's ``bitgen_t`` interface, no unboxing.

A compiled kernel that draws random numbers gets the address of a generator's
``bitgen_t`` struct (numpy's C interface of every bit generator: the state pointer and
its ``next_uint64`` / ``next_uint32`` / ``next_double`` functions, published as
``bit_generator.ctypes.bit_generator``), not the ``np.random.Generator`` object. Two
reasons: numba 0.68 keeps memory for every ``Generator`` object it unboxes (a slow leak
over many episodes, each with fresh generators), and unboxing costs a few microseconds a
call. The draws go through the bit generator's own functions, so they are numpy's numbers
and leave the generator exactly where numpy would.

:class:`Generators` keeps N generators together with their addresses (an ``uintp``
array for the kernels): the generators stay referenced as long as the addresses are in
use, and the addresses follow every replacement. :func:`next_uint64` and
:func:`next_double` are the compiled draws from an address.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence

import numpy as np
from llvmlite import ir
from numba import types
from numba.core.extending import intrinsic

#: positions of the function pointers in numpy's ``bitgen_t`` (after ``void *state``)
_NEXT_UINT64, _NEXT_DOUBLE = 1, 3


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


class Generators(Sequence):
    """N generators and their ``bitgen_t`` addresses (:attr:`addresses`, ``uintp (N,)``).

    Indexing and iteration give the generators; item assignment replaces one and its
    address together. Pickles as the generators (the addresses are recomputed).
    """

    def __init__(self, rngs: Iterable[np.random.Generator]):
        self._rngs = list(rngs)
        self.addresses = np.array([address(g) for g in self._rngs], dtype=np.uintp)

    def __getitem__(self, n):
        return self._rngs[n]

    def __setitem__(self, n: int, rng: np.random.Generator) -> None:
        self.addresses[n] = address(rng)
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
    """The ``uintp`` addresses of ``rngs`` (a :class:`Generators` gives its own array)."""
    if isinstance(rngs, Generators):
        return rngs.addresses
    return np.array([address(g) for g in rngs], dtype=np.uintp)
