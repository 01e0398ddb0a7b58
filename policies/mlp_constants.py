"""A learned agent's decision compiled for its own network: the weights, sizes and activations as constants.

:func:`constant_kernels` takes a :class:`policies.mlp_kernel.PackedMLP` of one to three
hidden layers and compiles its decisions (``policies.sb3_policy.SB3Policy``'s compiled path)
with the network frozen into the code. A central agent's:

- ``directions(x, out)``: the network's action on the float32 (D,) observation ``x``,
  written into the float64 (K, 2) ``out`` (every robot moving);
- ``directions_stopped(x, stopped, out)``: the same, the rows of the ``stopped`` (bool
  (K,)) robots zero (:func:`policies.mlp_kernel.central_directions`);
- ``decision(x, stopped, positions, out, d_min, step_length, margin, min_norm)``: then the
  d_min projection's usual case (:func:`policies.mlp_kernel.central_decision`): True with
  ``out`` the projection's actions, or False with ``out`` the unprojected directions, for
  the caller to project.

A shared per-robot agent's (a network of two outputs; at K = 1 its decision is
``directions`` on the one robot's observation):

- ``rows(x, stopped, out)``: the network on each moving robot's row of the float32 (K, D)
  per-robot observations ``x`` (:func:`policies.mlp_kernel.shared_directions`);
- ``rows_decision(x, stopped, positions, out, d_min, step_length, margin, min_norm)``: then
  the projection's usual case, as ``decision`` (:func:`policies.mlp_kernel.shared_decision`).

The operations are those of :func:`policies.mlp_kernel._forward_nb` in the same order (each
output's sum over its inputs from zero, then the bias, the activation, the SAC squash, the
clip), so the actions are the generic kernel's bit for bit (``tests/test_mlp_constants.py``;
a NaN of a non-finite input may differ in its sign bit), and through it the NumPy
reference's to float32 rounding (``tests/test_mlp_kernel.py``).

Why: right after an env step, when the caches hold the filter's data, a call of the generic
kernel at K = 1 took 8.5-9 us of the decision's 10-11. What made it slow was not the
arithmetic (about 1 us warm) but the call: every array passed in or handed back costs
0.5-2.5 us there (numba unboxes it, or makes a NumPy array of its result), and a layout
read at run time keeps the loops generic. Here the weights are constants (no argument),
the result goes into an array the caller made (no array handed back), and the sizes are
known to the compiler: 5-6 us in the same place, measured side by side
(``python -m benchmarks.bench_learned``).

Compiled with ``cache=True``, each network's kernels under names of its own (a digest of
its weights and of the source they compile from): each compiles once per machine (2-5 s at
its first call) and loads from numba's cache after that (milliseconds), once per process:
:func:`constant_kernels` keeps one :class:`ConstantKernels` per network, and its
:meth:`ConstantKernels.ready` checks a kernel against the generic one before it is used.
"""

from __future__ import annotations

import hashlib
import sys
from collections.abc import Callable
from pathlib import Path

import numba as nb
import numpy as np

from .mlp_kernel import (
    PackedMLP,
    _tanh,
    central_decision,
    central_directions,
    shared_decision,
    shared_directions,
)
from .projection import feasible_directions_as_is

#: The deepest network compiled here (hidden layers); a deeper one keeps the generic kernel.
MAX_HIDDEN = 3

#: Argument types of ``directions`` that every float32 (D,) observation has: any strides,
#: any alignment, read only (the kernel only reads it), and the float64 (K, 2) result the
#: caller makes. ``Dispatcher.compile`` of these gives the compiled function itself, which a
#: caller that has checked the observation's class, dtype and ndim calls without numba's
#: dispatcher (its call converts the arguments without a check of their types).
DIRECTIONS_ANY_LAYOUT = (
    nb.types.Array(nb.float32, 1, "A", readonly=True, aligned=False),
    nb.types.Array(nb.float64, 2, "C"),
)


class ConstantKernels:
    """The compiled decisions of one network (see the module docstring): each kernel compiles,
    or loads from numba's cache, at its first call; :meth:`ready` makes that call and checks
    the result against the generic kernel, bit for bit, before a policy relies on it."""

    def __init__(self, net: PackedMLP, kernels: dict) -> None:
        self.net = net
        self.directions = kernels["directions"]
        self.directions_stopped = kernels["directions_stopped"]
        self.decision = kernels["decision"]
        self.rows = kernels["rows"]
        self.rows_decision = kernels["rows_decision"]
        self._checked: dict[str, bool] = {}
        self._direct = None

    @property
    def num_inputs(self) -> int:
        """The network's inputs (an observation's length)."""
        return self.net.num_inputs

    @property
    def num_outputs(self) -> int:
        """The network's outputs."""
        return self.net.num_outputs

    @property
    def num_robots(self) -> int:
        """K of a central agent with this network (two outputs per robot)."""
        return self.num_outputs // 2

    @property
    def direct_directions(self) -> Callable[[np.ndarray, np.ndarray], None]:
        """The compiled ``directions`` of :data:`DIRECTIONS_ANY_LAYOUT` itself (no dispatcher)."""
        if self._direct is None:
            self._direct = self.directions.compile(DIRECTIONS_ANY_LAYOUT)
        return self._direct

    def ready(self, names: tuple[str, ...]) -> bool:
        """True once each kernel of ``names`` (``"direct"`` for :attr:`direct_directions`) has
        given the generic kernel's results bit for bit on sample arguments (checked once per
        process; the first check compiles it, or loads it from numba's cache)."""
        for name in names:
            if name not in self._checked:
                self._checked[name] = _same_as_generic(self, name)
            if not self._checked[name]:
                return False
        return True


def _same_as_generic(kernels: ConstantKernels, name: str) -> bool:
    """``kernels``' ``name`` against :mod:`policies.mlp_kernel` on fixed sample arguments: a
    spread observation (no random draw), a stopped robot, the projection's usual case and
    the other; rows for two robots."""
    net = kernels.net
    p, lay = net.params, net.layout
    rows = name.startswith("rows")
    k = 2 if rows else kernels.num_robots
    d = net.num_inputs
    x = (np.sin(np.arange(d * k, dtype=np.float64) * 1.7) * 3.0).astype(np.float32).reshape(k, d)
    x = x if rows else x[0].copy()
    stopped_sets = [np.zeros(k, dtype=np.bool_), np.arange(k) == k - 1]
    spread = np.stack([np.arange(k) * 50.0, np.zeros(k)], axis=1)
    packed = np.zeros((k, 2))
    out = np.empty((k, 2))
    try:
        for stopped in stopped_sets:
            if name in ("directions", "direct"):
                if stopped.any():
                    continue
                (kernels.direct_directions if name == "direct" else kernels.directions)(x, out)
                expected = central_directions(x, p, lay, stopped)
            elif name == "directions_stopped":
                kernels.directions_stopped(x, stopped, out)
                expected = central_directions(x, p, lay, stopped)
            elif name == "rows":
                kernels.rows(x, stopped, out)
                expected = shared_directions(x, p, lay, stopped)
            else:
                generic = central_decision if name == "decision" else shared_decision
                for positions in (spread, packed):
                    done = getattr(kernels, name)(x, stopped, positions, out, 4.0, 1.0, 0.5, 1e-8)
                    expected, expected_done = generic(x, p, lay, stopped, positions, 4.0, 1.0, 0.5, 1e-8)
                    if done != expected_done or not _same_bits(out, expected):
                        return False
                continue
            if not _same_bits(out, expected):
                return False
    except Exception:  # noqa: BLE001 - a kernel that cannot run here is not used
        return False
    return True


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.tobytes() == np.ascontiguousarray(b, dtype=a.dtype).tobytes()


@nb.njit(inline="always")
def _dense(src, w, b, act, n_in, n_out):  # pragma: no cover - compiled
    """``act(src @ w + b)`` as :func:`policies.mlp_kernel._forward_nb` computes a layer (the
    sums from zero over the inputs in turn, then the bias): float32 (n_out,)."""
    dst = np.empty(n_out, dtype=np.float32)
    for j in range(n_out):
        dst[j] = 0.0
    for i in range(n_in):
        xi = src[i]
        for j in range(n_out):
            dst[j] += xi * w[i, j]
    for j in range(n_out):
        dst[j] += b[j]
    if act == 1:
        for j in range(n_out):
            dst[j] = _tanh(dst[j])
    elif act == 2:
        for j in range(n_out):
            dst[j] = max(dst[j], np.float32(0.0))
    return dst


@nb.njit(inline="always")
def _hidden(x, depth, w1, b1, a1, n0, n1, w2, b2, a2, n2, w3, b3, a3, n3):  # pragma: no cover - compiled
    """The ``depth`` (1-3) hidden layers on ``x``: the last one's float32 values (the unused
    layers' arrays are placeholders; ``depth`` is a constant, so their branches fold away)."""
    h = _dense(x, w1, b1, a1, n0, n1)
    if depth >= 2:
        h = _dense(h, w2, b2, a2, n1, n2)
    if depth >= 3:
        h = _dense(h, w3, b3, a3, n2, n3)
    return h


@nb.njit(inline="always")
def _action(h, j, w, b, act, n_in, low, high, squash):  # pragma: no cover - compiled
    """Output ``j`` of the last layer on ``h``: its activation, the squash, the clip (float32)."""
    v = np.float32(0.0)
    for i in range(n_in):
        v += h[i] * w[i, j]
    v += b[j]
    if act == 1:
        v = _tanh(v)
    elif act == 2:
        v = max(v, np.float32(0.0))
    lo, hi = low[j], high[j]
    if squash:
        v = lo + np.float32(0.5) * (_tanh(v) + np.float32(1.0)) * (hi - lo)
    return min(max(v, lo), hi)


@nb.njit(inline="always")
def _as_is(positions, raw, moving, d_min, step_length, margin, out):  # pragma: no cover - compiled
    """The projection's usual case on the network's ``raw`` directions: True with ``out`` its
    actions, or False with ``out`` the raw directions (:func:`feasible_directions_as_is`)."""
    if feasible_directions_as_is(positions, raw, moving, d_min, step_length, margin, out):
        return True
    out[:] = raw
    return False


@nb.njit(inline="always")
def _check_rows(x, stopped, out, n_in, n_out):  # pragma: no cover - compiled
    """A per-robot network's arguments: (K, n_in) rows, K flags, (K, 2) results."""
    if n_out != 2:
        raise ValueError("a per-robot network has two outputs")
    if x.shape[1] != n_in:
        raise ValueError("the observation's length is not the network's input")
    if x.shape[0] != stopped.shape[0] or out.shape[0] != stopped.shape[0] or out.shape[1] != 2:
        raise ValueError("x needs one observation row, stopped one flag and out one (2,) row per robot")


def constant_kernels(net: PackedMLP) -> ConstantKernels | None:
    """The network's compiled decisions (one object per network and process), or None when it
    has no hidden layer, more than :data:`MAX_HIDDEN`, or an odd number of outputs."""
    key = _network_digest(net)
    if key not in _KERNELS:
        _KERNELS[key] = _build(net, key)
    return _KERNELS[key]


def _build(net: PackedMLP, digest: str) -> ConstantKernels | None:
    layout, params = net.layout, net.params
    rows = [tuple(int(v) for v in row) for row in layout[:-1]]
    depth = len(rows) - 1
    if not 1 <= depth <= MAX_HIDDEN or rows[-1][1] % 2:
        return None
    layers = [
        (_own(params[w_at : w_at + n_in * n_out].reshape(n_in, n_out)), _own(params[b_at : b_at + n_out]), act, n_out)
        for n_in, n_out, act, w_at, b_at in rows
    ]
    placeholder = (np.zeros((1, 1), dtype=np.float32), np.zeros(1, dtype=np.float32), 0, 1)
    hidden, (wo, bo, ao, n_act) = layers[:-1] + [placeholder] * (MAX_HIDDEN - depth), layers[-1]
    (w1, b1, a1, n1), (w2, b2, a2, n2), (w3, b3, a3, n3) = hidden
    n0, n_h, k = rows[0][0], rows[-1][0], n_act // 2
    low_at, high_at, squash = (int(v) for v in layout[-1, :3])
    low, high, squash = _own(params[low_at : low_at + n_act]), _own(params[high_at : high_at + n_act]), bool(squash)

    # Every name a kernel reads from here is an array, an int or a bool (numba freezes them
    # into the code and keys its cache by them); the code is in the module-level helpers.
    def directions(x, out):  # pragma: no cover - compiled
        if x.shape[0] != n0:
            raise ValueError("the observation's length is not the network's input")
        if out.shape[0] != k or out.shape[1] != 2:
            raise ValueError("out must be (K, 2), one row per robot")
        h = _hidden(x, depth, w1, b1, a1, n0, n1, w2, b2, a2, n2, w3, b3, a3, n3)
        for j in range(n_act):
            out[j // 2, j % 2] = np.float64(_action(h, j, wo, bo, ao, n_h, low, high, squash))

    def directions_stopped(x, stopped, out):  # pragma: no cover - compiled
        if x.shape[0] != n0:
            raise ValueError("the observation's length is not the network's input")
        if stopped.shape[0] != k or out.shape[0] != k or out.shape[1] != 2:
            raise ValueError("stopped needs one flag and out one (2,) row per robot")
        h = _hidden(x, depth, w1, b1, a1, n0, n1, w2, b2, a2, n2, w3, b3, a3, n3)
        for j in range(n_act):
            v = _action(h, j, wo, bo, ao, n_h, low, high, squash)
            out[j // 2, j % 2] = 0.0 if stopped[j // 2] else np.float64(v)

    def decision(x, stopped, positions, out, d_min, step_length, margin, min_norm):  # pragma: no cover - compiled
        if x.shape[0] != n0:
            raise ValueError("the observation's length is not the network's input")
        if stopped.shape[0] != k or out.shape[0] != k or out.shape[1] != 2:
            raise ValueError("stopped needs one flag and out one (2,) row per robot")
        if positions.shape[0] != k or positions.shape[1] != 2:
            raise ValueError("positions must be (K, 2), one row per robot")
        h = _hidden(x, depth, w1, b1, a1, n0, n1, w2, b2, a2, n2, w3, b3, a3, n3)
        raw = np.zeros((k, 2))
        moving = np.zeros(k, dtype=np.bool_)
        for r in range(k):
            if not stopped[r]:
                dx = np.float64(_action(h, 2 * r, wo, bo, ao, n_h, low, high, squash))
                dy = np.float64(_action(h, 2 * r + 1, wo, bo, ao, n_h, low, high, squash))
                raw[r, 0], raw[r, 1] = dx, dy
                moving[r] = np.sqrt(dx * dx + dy * dy) > min_norm  # np.linalg.norm's, bit for bit
        return _as_is(positions, raw, moving, d_min, step_length, margin, out)

    def rows(x, stopped, out):  # pragma: no cover - compiled
        _check_rows(x, stopped, out, n0, n_act)
        for r in range(x.shape[0]):
            out[r, 0], out[r, 1] = 0.0, 0.0
            if not stopped[r]:
                h = _hidden(x[r], depth, w1, b1, a1, n0, n1, w2, b2, a2, n2, w3, b3, a3, n3)
                out[r, 0] = np.float64(_action(h, 0, wo, bo, ao, n_h, low, high, squash))
                out[r, 1] = np.float64(_action(h, 1, wo, bo, ao, n_h, low, high, squash))

    def rows_decision(x, stopped, positions, out, d_min, step_length, margin, min_norm):  # pragma: no cover - compiled
        _check_rows(x, stopped, out, n0, n_act)
        kr = x.shape[0]
        if positions.shape[0] != kr or positions.shape[1] != 2:
            raise ValueError("positions must be (K, 2), one row per robot")
        raw = np.zeros((kr, 2))
        moving = np.zeros(kr, dtype=np.bool_)
        for r in range(kr):
            if not stopped[r]:
                h = _hidden(x[r], depth, w1, b1, a1, n0, n1, w2, b2, a2, n2, w3, b3, a3, n3)
                dx = np.float64(_action(h, 0, wo, bo, ao, n_h, low, high, squash))
                dy = np.float64(_action(h, 1, wo, bo, ao, n_h, low, high, squash))
                raw[r, 0], raw[r, 1] = dx, dy
                moving[r] = np.sqrt(dx * dx + dy * dy) > min_norm  # np.linalg.norm's, bit for bit
        return _as_is(positions, raw, moving, d_min, step_length, margin, out)

    kernels = {
        name: _compiled(fn, digest)
        for name, fn in (
            ("directions", directions),
            ("directions_stopped", directions_stopped),
            ("decision", decision),
            ("rows", rows),
            ("rows_decision", rows_decision),
        )
    }
    return ConstantKernels(net, kernels)


def _own(a: np.ndarray) -> np.ndarray:
    """A float32 copy of ``a`` with numpy's own float32 dtype object: numba keys its cache by
    the pickle of the closure's arrays together, and an unpickled network's equal dtype
    object, pickled beside numpy's own, would make another key (a cache miss)."""
    return np.ascontiguousarray(a).astype(np.float32)


def _compiled(fn, digest: str):
    """``fn`` compiled (at its first call) under a name of its own network's: numba keeps one
    cache index per function name, so two networks never write into the same index (two
    processes saving different networks at once could otherwise pair one's key with the
    other's code), and an edit of the code they are built from starts new entries."""
    fn.__qualname__ = f"{fn.__qualname__}_{digest}"
    return nb.njit(cache=True, nogil=True, error_model="numpy")(fn)


def _network_digest(net: PackedMLP) -> str:
    """16 hex digits of the network (its arrays) and of the source the kernels compile from."""
    global _SOURCE_DIGEST
    if _SOURCE_DIGEST is None:
        from slass_env.belief import vmath

        from . import mlp_kernel, projection

        h = hashlib.sha256()
        for module in (sys.modules[__name__], mlp_kernel, projection, vmath):
            h.update(Path(module.__file__).read_bytes())
        _SOURCE_DIGEST = h.digest()
    h = hashlib.sha256(_SOURCE_DIGEST)
    for a in (net.params, net.layout):
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


_SOURCE_DIGEST: bytes | None = None
#: One ConstantKernels per network and process (its dispatchers keep what they compiled or loaded).
_KERNELS: dict[str, ConstantKernels | None] = {}
