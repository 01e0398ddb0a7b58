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
clip), so the actions are the generic kernel's bit for bit (``tests/test_mlp_kernel.py``),
and through it the NumPy reference's to float32 rounding.

Why: right after an env step, when the caches hold the filter's data, a call of the generic
kernel at K = 1 took 8.5-9 us of the decision's 10-11. What made it slow was not the
arithmetic (about 1 us warm) but the call: every array passed in or handed back costs
0.5-2.5 us there (numba unboxes it, or makes a NumPy array of its result), and a layout
read at run time keeps the loops generic. Here the weights are constants (no argument),
the result goes into an array the caller made (no array handed back), and the sizes are
known to the compiler: 5-6 us in the same place, measured side by side
(``python -m benchmarks.bench_learned``).

Compiled with ``cache=True``: numba keys its cache of these closures by their constants, so
each network compiles once per machine (about a second at its first decision) and loads
from the cache after that.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from .mlp_kernel import PackedMLP, _tanh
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


class ConstantKernels(NamedTuple):
    """The compiled decisions of one network (see the module docstring); each compiles at its first call."""

    directions: object
    directions_stopped: object
    decision: object
    rows: object
    rows_decision: object
    num_inputs: int
    num_outputs: int

    @property
    def num_robots(self) -> int:
        """K of a central agent with this network (two outputs per robot)."""
        return self.num_outputs // 2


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
def _check_rows(x, stopped, out, n_in, n_out):  # pragma: no cover - compiled
    """A per-robot network's arguments: (K, n_in) rows, K flags, (K, 2) results."""
    if n_out != 2:
        raise ValueError("a per-robot network has two outputs")
    if x.shape[1] != n_in:
        raise ValueError("the observation's length is not the network's input")
    if x.shape[0] != stopped.shape[0] or out.shape[0] != stopped.shape[0] or out.shape[1] != 2:
        raise ValueError("x needs one observation row, stopped one flag and out one (2,) row per robot")


def constant_kernels(net: PackedMLP) -> ConstantKernels | None:
    """The network's compiled decisions, or None when it has no hidden layer, more than
    :data:`MAX_HIDDEN`, or an odd number of outputs (not a central agent's (K, 2))."""
    layout, params = net.layout, net.params
    rows = [tuple(int(v) for v in row) for row in layout[:-1]]
    depth = len(rows) - 1
    if not 1 <= depth <= MAX_HIDDEN or rows[-1][1] % 2:
        return None
    layers = [
        (params[w_at : w_at + n_in * n_out].reshape(n_in, n_out).copy(), params[b_at : b_at + n_out].copy(), act, n_out)
        for n_in, n_out, act, w_at, b_at in rows
    ]
    placeholder = (np.zeros((1, 1), dtype=np.float32), np.zeros(1, dtype=np.float32), 0, 1)
    hidden, (wo, bo, ao, n_act) = layers[:-1] + [placeholder] * (MAX_HIDDEN - depth), layers[-1]
    (w1, b1, a1, n1), (w2, b2, a2, n2), (w3, b3, a3, n3) = hidden
    n0, n_h, k = rows[0][0], rows[-1][0], n_act // 2
    low_at, high_at, squash = (int(v) for v in layout[-1, :3])
    low, high, squash = params[low_at : low_at + n_act].copy(), params[high_at : high_at + n_act].copy(), bool(squash)

    # Every name a kernel reads from here is an array, an int or a bool (numba freezes them
    # into the code and keys its cache by them); the code is in the module-level helpers.
    @nb.njit(cache=True, nogil=True, error_model="numpy")
    def directions(x, out):  # pragma: no cover - compiled
        if x.shape[0] != n0:
            raise ValueError("the observation's length is not the network's input")
        if out.shape[0] != k or out.shape[1] != 2:
            raise ValueError("out must be (K, 2), one row per robot")
        h = _hidden(x, depth, w1, b1, a1, n0, n1, w2, b2, a2, n2, w3, b3, a3, n3)
        for j in range(n_act):
            out[j // 2, j % 2] = np.float64(_action(h, j, wo, bo, ao, n_h, low, high, squash))

    @nb.njit(cache=True, nogil=True, error_model="numpy")
    def directions_stopped(x, stopped, out):  # pragma: no cover - compiled
        if x.shape[0] != n0:
            raise ValueError("the observation's length is not the network's input")
        if stopped.shape[0] != k or out.shape[0] != k or out.shape[1] != 2:
            raise ValueError("stopped needs one flag and out one (2,) row per robot")
        h = _hidden(x, depth, w1, b1, a1, n0, n1, w2, b2, a2, n2, w3, b3, a3, n3)
        for j in range(n_act):
            v = _action(h, j, wo, bo, ao, n_h, low, high, squash)
            out[j // 2, j % 2] = 0.0 if stopped[j // 2] else np.float64(v)

    @nb.njit(cache=True, nogil=True, error_model="numpy")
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
        if feasible_directions_as_is(positions, raw, moving, d_min, step_length, margin, out):
            return True
        out[:] = raw
        return False

    @nb.njit(cache=True, nogil=True, error_model="numpy")
    def rows(x, stopped, out):  # pragma: no cover - compiled
        _check_rows(x, stopped, out, n0, n_act)
        for r in range(x.shape[0]):
            out[r, 0], out[r, 1] = 0.0, 0.0
            if not stopped[r]:
                h = _hidden(x[r], depth, w1, b1, a1, n0, n1, w2, b2, a2, n2, w3, b3, a3, n3)
                out[r, 0] = np.float64(_action(h, 0, wo, bo, ao, n_h, low, high, squash))
                out[r, 1] = np.float64(_action(h, 1, wo, bo, ao, n_h, low, high, squash))

    @nb.njit(cache=True, nogil=True, error_model="numpy")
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
        if feasible_directions_as_is(positions, raw, moving, d_min, step_length, margin, out):
            return True
        out[:] = raw
        return False

    return ConstantKernels(directions, directions_stopped, decision, rows, rows_decision, n0, n_act)
