"""A learned agent's decision as one numba kernel: its MLP on one observation, then the d_min projection's usual case.

:class:`policies.learned.policy.NumpyMLP` is the readable NumPy reference of the network (a
batch of observations through ``x @ W + b`` and the activations, then the SAC squash and
the clip to the action bounds); :class:`PackedMLP` lays the same layers out in two arrays
and :func:`_forward_nb` runs one observation through them, compared with the reference in
``tests/test_mlp_kernel.py``. Everything is float32, as in the reference; the sums of the
matrix products run in another order (the reference's BLAS blocks them), so the two agree
to float32 rounding (a few 1e-7 on actions in [-1, 1]), not bit for bit.

:func:`central_directions` and :func:`central_decision` are
:meth:`policies.learned.policy.SB3Policy._act`'s NumPy path for a central agent in one call:
the directions (stopped robots zero), and, in the second, the projection of eq. (12) when
it keeps every control (:func:`policies.projection.feasible_directions_as_is`, the same bits
as :func:`policies.projection.feasible_directions`). :func:`shared_directions` and
:func:`shared_decision` are the same for a shared per-robot agent: its network on each
moving robot's row of the (K, D) per-robot observations.

Why: a learned agent's decision is a few small matrix products; as NumPy calls each costs
a microsecond or more of Python overhead (some 20 calls a decision, and more when the
caches are cold, as they are after an env step). In one kernel a decision takes about 4
us with warm caches and 10-25 us right after an env step, 3-4x less than on the NumPy
path (``slass bench``: the MI-vs-learned table). An agent loaded from a file decides on
:mod:`policies.mlp_constants` instead: these kernels' operations on its network compiled
with the weights as constants, a third less again; these kernels are its reference.

Compiled with ``cache=True``: the first process on a machine compiles (a few seconds);
later ones load the cache.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from slass_env.belief.vmath import exp_taylor

from ..projection import feasible_directions_as_is

#: Activation codes of a layer in :attr:`PackedMLP.layout`, by the reference's layer names (0: none).
ACTIVATIONS = {"tanh": 1, "relu": 2}


class PackedMLP:
    """A plain MLP (linear layers, each followed by at most one activation) for :func:`_forward_nb`.

    Two arrays, so that a call of the kernel unboxes few arguments (every one adds to the
    cost of a call, the more when the caches are cold, as they are after an env step):

    params: float32, every layer's ``W (inputs, outputs)`` (row-major) and ``b``, then the
        action bounds ``low`` and ``high``.
    layout: int64 (L + 1, 5). Row ``l < L``: layer ``l``'s inputs, outputs, activation code
        (:data:`ACTIVATIONS`), offset of ``W`` and of ``b`` in ``params``. Row ``L``: offset of
        ``low`` and of ``high``, 1 for the SAC squash ``low + (tanh(x) + 1) (high - low) / 2``
        before the clip (else 0), the widest layer or input, 0.
    """

    def __init__(self, params: np.ndarray, layout: np.ndarray) -> None:
        self.params = np.ascontiguousarray(params, dtype=np.float32)
        self.layout = np.ascontiguousarray(layout, dtype=np.int64)
        self.num_inputs = int(self.layout[0, 0])
        self.num_outputs = int(self.layout[-2, 1])

    @classmethod
    def from_layers(cls, layers: list, squash: bool, low: np.ndarray, high: np.ndarray) -> PackedMLP | None:
        """The packing of :class:`policies.learned.policy.NumpyMLP`'s ``layers`` (``[(W (in, out), b) |
        "tanh" | "relu"]``); None when they are not linear layers each followed by at most one
        activation, or do not chain (the caller keeps the NumPy reference)."""
        linear: list[list] = []  # [W, b, activation code]
        for layer in layers:
            if isinstance(layer, str):
                if not linear or linear[-1][2] != 0 or layer not in ACTIVATIONS:
                    return None  # an activation first, two in a row, or an unknown one
                linear[-1][2] = ACTIVATIONS[layer]
                continue
            w, b = (np.asarray(a, dtype=np.float32) for a in layer)
            if w.ndim != 2 or b.shape != (w.shape[1],) or (linear and linear[-1][0].shape[1] != w.shape[0]):
                return None
            linear.append([w, b, 0])
        low, high = (np.asarray(a, dtype=np.float32).reshape(-1) for a in (low, high))
        if not linear or low.shape != (linear[-1][0].shape[1],) or high.shape != low.shape:
            return None
        parts, rows, at = [], [], 0
        for w, b, act in linear:
            rows.append((w.shape[0], w.shape[1], act, at, at + w.size))
            parts += [w.ravel(), b]
            at += w.size + b.size
        width = max(max(w.shape) for w, _, _ in linear)
        rows.append((at, at + low.size, int(bool(squash)), width, 0))
        return cls(np.concatenate([*parts, low, high]), np.array(rows, dtype=np.int64))

    def forward(self, obs: np.ndarray) -> np.ndarray:
        """(A,) float32: the action of one observation (``obs`` of ``num_inputs`` values)."""
        return _forward_nb(self._input(obs), self.params, self.layout)

    def _input(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim != 1:
            x = x.reshape(-1)
        if x.shape[0] != self.num_inputs:
            raise ValueError(f"observation must have {self.num_inputs} values, got shape {np.shape(obs)}")
        return x


@nb.njit(inline="always")
def _tanh(v):  # pragma: no cover - compiled
    """tanh of a float32, in float64 arithmetic without a call, so that a loop over a layer
    vectorises (a libm ``tanhf`` per value keeps it scalar: about half of the forward pass).

    ``exp(-2|v|)`` is ``exp_taylor(-2|v| / 128) ** 128`` (7 squarings; relative error below
    1e-13), ``tanh|v| = (1 - e) / (1 + e)``, or its series to the 7th power below 2**-10
    (where the subtraction would cancel); rounded to float32 it is the correctly rounded
    tanh but for values within 1e-13 of a rounding boundary (NaN stays NaN)."""
    a = abs(np.float64(v))
    a = a if not a > 20.0 else 20.0  # type: ignore[assignment]  # a float either way; tanh(20) is 1 to double precision
    e = exp_taylor(a * (-2.0 / 128.0))
    e = e * e  # 7 squarings, written out (a loop here would keep the caller's loop scalar)
    e = e * e
    e = e * e
    e = e * e
    e = e * e
    e = e * e
    e = e * e
    a2 = a * a
    series = a * (1.0 + a2 * (-1.0 / 3.0 + a2 * (2.0 / 15.0 - a2 * (17.0 / 315.0))))
    t = series if a < 0.0009765625 else (1.0 - e) / (1.0 + e)
    return np.float32(np.copysign(t, np.float64(v)))


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _forward_nb(x, params, layout):  # pragma: no cover - compiled
    """The reference's ``x @ W + b`` and activation per layer, squash, clip, for one observation
    (two scratch rows of the widest layer's width; the loops over a layer's outputs are
    vectorised: ``error_model="numpy"``, as a division that may raise would keep them scalar)."""
    n_layers = layout.shape[0] - 1
    low_at, high_at, squash, width = layout[n_layers, 0], layout[n_layers, 1], layout[n_layers, 2], layout[n_layers, 3]
    scratch = np.empty((2, width), dtype=np.float32)
    src, dst = scratch[0], scratch[1]
    src[: x.shape[0]] = x
    n_out = x.shape[0]
    for layer in range(n_layers):
        n_in, n_out, act, w_at, b_at = layout[layer]
        w = params[w_at : w_at + n_in * n_out].reshape((n_in, n_out))
        b = params[b_at : b_at + n_out]
        y = dst[:n_out]
        y[:] = 0.0
        for i in range(n_in):
            xi = src[i]
            for j in range(n_out):
                y[j] += xi * w[i, j]
        for j in range(n_out):
            y[j] += b[j]
        if act == 1:
            for j in range(n_out):
                y[j] = _tanh(y[j])
        elif act == 2:
            for j in range(n_out):
                y[j] = max(y[j], np.float32(0.0))
        src, dst = dst, src
    out = np.empty(n_out, dtype=np.float32)
    for j in range(n_out):
        v, low, high = src[j], params[low_at + j], params[high_at + j]
        if squash:
            v = low + np.float32(0.5) * (_tanh(v) + np.float32(1.0)) * (high - low)
        out[j] = min(max(v, low), high)
    return out


@nb.njit(inline="always")
def _central_directions(x, params, layout, stopped):  # pragma: no cover - compiled
    """The central network on ``x (D,)``: (K, 2) float64, stopped rows zero (sizes checked:
    the kernels read ``x`` and ``stopped`` without bounds checks)."""
    if x.shape[0] != layout[0, 0]:
        raise ValueError("the observation's length is not the network's input")
    if 2 * stopped.shape[0] != layout[layout.shape[0] - 2, 1]:
        raise ValueError("stopped needs one flag per robot (half the network's outputs)")
    action = _forward_nb(x, params, layout)
    k = stopped.shape[0]
    directions = np.zeros((k, 2))
    for r in range(k):
        if not stopped[r]:
            directions[r, 0], directions[r, 1] = np.float64(action[2 * r]), np.float64(action[2 * r + 1])
    return directions


@nb.njit(cache=True, nogil=True, error_model="numpy")
def central_directions(
    x: np.ndarray, params: np.ndarray, layout: np.ndarray, stopped: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled
    """The decision of a central agent without the projection: the network's action on the
    float32 (D,) observation ``x`` (``params``, ``layout``: a :class:`PackedMLP`'s) as
    directions (K, 2) float64, the rows of the ``stopped`` (bool (K,)) robots zero."""
    return _central_directions(x, params, layout, stopped)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def central_decision(
    x: np.ndarray,
    params: np.ndarray,
    layout: np.ndarray,
    stopped: np.ndarray,
    positions: np.ndarray,
    d_min: float,
    step_length: float,
    margin: float,
    min_norm: float,
) -> tuple[np.ndarray, bool]:  # pragma: no cover - compiled
    """The decision of a central agent with the d_min projection: ``(directions, done)``.

    :func:`central_directions`, then the projection on the float64 (K, 2) estimated robot
    ``positions``; the robots that move are those with a direction longer than ``min_norm``.
    When :func:`policies.projection.project_controls` would keep every control, the decision
    is :func:`policies.projection.feasible_directions`' actions, ``done`` True; otherwise the
    directions come back unprojected with ``done`` False, for the caller to project.
    """
    directions = _central_directions(x, params, layout, stopped)
    return _as_is(directions, stopped, positions, d_min, step_length, margin, min_norm)


@nb.njit(inline="always")
def _as_is(directions, stopped, positions, d_min, step_length, margin, min_norm):  # pragma: no cover - compiled
    """``(feasible_directions' actions, True)`` when the projection keeps every control, else
    ``(directions, False)``; the robots that move: not stopped, a direction longer than ``min_norm``."""
    k = stopped.shape[0]
    if positions.shape[0] != k or positions.shape[1] != 2:
        raise ValueError("positions must be (K, 2), one row per robot")
    moving = np.zeros(k, dtype=np.bool_)
    for r in range(k):
        if not stopped[r]:
            dx, dy = directions[r, 0], directions[r, 1]
            moving[r] = np.sqrt(dx * dx + dy * dy) > min_norm  # np.linalg.norm's, bit for bit
    out = np.empty((k, 2))
    if feasible_directions_as_is(positions, directions, moving, d_min, step_length, margin, out):
        return out, True
    return directions, False


@nb.njit(inline="always")
def _shared_directions(x, params, layout, stopped):  # pragma: no cover - compiled
    """One per-robot network on each moving robot's row of ``x (K, D)``: (K, 2) float64, stopped rows zero."""
    if x.shape[0] != stopped.shape[0]:
        raise ValueError("x needs one observation row per robot (stopped has one flag per robot)")
    if x.shape[1] != layout[0, 0]:
        raise ValueError("the observation's length is not the network's input")
    if layout[layout.shape[0] - 2, 1] != 2:
        raise ValueError("a per-robot network has two outputs")
    k = stopped.shape[0]
    directions = np.zeros((k, 2))
    for r in range(k):
        if not stopped[r]:
            action = _forward_nb(x[r], params, layout)
            directions[r, 0], directions[r, 1] = np.float64(action[0]), np.float64(action[1])
    return directions


@nb.njit(cache=True, nogil=True, error_model="numpy")
def shared_directions(
    x: np.ndarray, params: np.ndarray, layout: np.ndarray, stopped: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled
    """The decision of a shared per-robot agent without the projection: its network on each
    moving robot's float32 observation (``x (K, D)``, one row per robot) as directions (K, 2)
    float64, the rows of the ``stopped`` robots zero (the NumPy path runs them too, then zeroes them)."""
    return _shared_directions(x, params, layout, stopped)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def shared_decision(
    x: np.ndarray,
    params: np.ndarray,
    layout: np.ndarray,
    stopped: np.ndarray,
    positions: np.ndarray,
    d_min: float,
    step_length: float,
    margin: float,
    min_norm: float,
) -> tuple[np.ndarray, bool]:  # pragma: no cover - compiled
    """:func:`shared_directions`, then the projection's usual case as in :func:`central_decision`."""
    directions = _shared_directions(x, params, layout, stopped)
    return _as_is(directions, stopped, positions, d_min, step_length, margin, min_norm)
