"""A Stable-Baselines3 model as a :class:`policies.base.Policy` (``policies.make("sb3", model=...)``).

Two kinds of model, told apart by their ``route`` (or, without one, by the shapes of their
spaces):

- ``"central"``: trained on the Gymnasium env ``SLASS-v0``; it reads
  ``decision.observation`` and returns the flattened ``(2K,)`` directions.
- ``"shared"``: one network shared by every robot, trained on the PettingZoo parallel env
  through SuperSuit; it reads ``decision.agent_observations`` one robot at a time (as a
  batch) and returns one ``(2,)`` direction per robot.

``model`` is a path or the name of a shipped agent in ``policies/models/`` (``"ppo_K2"``).
Agents are files of the safe format of :mod:`policies.sb3_format` (``NAME.pt`` weights and
``NAME.json``, matched by name and sha256; loading runs no code from them). A legacy SB3
``.zip`` unpickles code, so it loads only with ``trust=True``; :func:`convert_zip` turns a
trusted one into the safe format.

With ``deterministic=True`` (the default) the policy network's mean action is computed by a
small NumPy forward pass copied from the torch weights at load time (checked against
``predict`` on sample observations; it falls back to ``predict`` when the architecture is
not a plain MLP). A central agent on flat observations runs it for one observation, and a
shared agent (``route="shared"``) for each moving robot's row of the per-robot observations,
with the d_min projection's usual case (nothing to project), as one numba kernel
(:mod:`policies.mlp_kernel`; the NumPy pass is its reference, the actions equal to float32
rounding; ``kernel=False`` keeps the NumPy pass). An agent loaded from a file runs its own
network compiled with the weights as constants (:mod:`policies.mlp_constants`, the generic
kernel's actions bit for bit): a central decision takes 6-10 microseconds at K = 1 and
10-15 at K = 2 right after an env step, over 100 times less than MI's at K = 1, 2 and 3
(``python -m benchmarks.bench_learned``, in ``slass bench``).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from slass_env.model.config import SLASSConfig

from .approach import approach_directions, near_the_zone
from .base import Decision, Policy
from .mlp_constants import ConstantKernels, constant_kernels
from .mlp_kernel import PackedMLP, central_decision, central_directions, shared_decision, shared_directions
from .options import real_option
from .projection import feasible_directions
from .sb3_format import UNTRUSTED_ZIP, load_agent, load_zip, read_metadata, save_agent

#: Where the shipped models live.
MODELS_DIR = Path(__file__).resolve().parent / "models"

ROUTES = ("central", "shared")

#: ``SB3Policy(kernel=...)``'s compiled kernels by name (besides True and False).
KERNELS = ("constants", "generic")

STALE_KERNELS = (
    "an agent's constant kernels (policies/mlp_constants.py) do not give the generic kernel's actions "
    "here (a stale or damaged numba cache: delete the __pycache__ folders of the installed policies "
    "package); it decides on the generic kernel, the same actions"
)

#: A direction shorter than this is no move (the projection leaves the robot in place).
MIN_DIRECTION_NORM = 1e-8

_F32, _F64 = np.dtype(np.float32), np.dtype(np.float64)


def shipped_models() -> list[str]:
    """Names of the models shipped in :data:`MODELS_DIR` (``"ppo_K2"``, ...)."""
    if not MODELS_DIR.is_dir():
        return []
    return sorted({p.stem for p in MODELS_DIR.iterdir() if p.suffix in (".pt", ".zip")})


def recommended_agent(num_robots: int) -> dict:
    """The shipped agent recommended for a team of ``num_robots`` (``models/recommended.json``):
    ``{"model": NAME, **options}`` (e.g. ``"project": True``, the d_min projection of eq. 12
    on its actions), the keyword arguments of :class:`SB3Policy`.

    Raises:
        ValueError: naming ``num_robots`` and the team sizes that have a recommended agent.
    """
    import json

    agents = json.loads((MODELS_DIR / "recommended.json").read_text())["agents"]
    if isinstance(num_robots, bool) or str(num_robots) not in agents:
        raise ValueError(
            f"num_robots: no learned agent is recommended for K = {num_robots!r}; for K in {sorted(agents)}"
        )
    entry = agents[str(num_robots)]
    return dict(entry) if isinstance(entry, dict) else {"model": entry}


def recommended_model(num_robots: int) -> str:
    """The name of the shipped agent recommended for ``num_robots`` (:func:`recommended_agent`)."""
    return recommended_agent(num_robots)["model"]


def resolve_model_path(path: str | Path) -> Path:
    """A model file from a path (``.pt``, its ``.json``, or a legacy ``.zip``) or a shipped-model
    name (``NAME.pt`` before ``NAME.zip`` in :data:`MODELS_DIR`, never a file of that name in
    the working directory: write ``./NAME.pt`` for that); ``FileNotFoundError`` naming it."""
    text = str(path)
    if not text:
        raise ValueError("SB3 model path is empty: pass a .pt or .zip path or a shipped model name")
    p = Path(text).expanduser()
    if p.suffix == ".json":  # an agent's JSON stands for its weights
        p = p.with_suffix(".pt")
    bare = "/" not in text and not text.startswith(".") and not text.startswith("~")
    if bare and p.suffix not in (".pt", ".zip"):  # a bare name: a shipped model, never ./NAME.pt
        candidates = [MODELS_DIR / (p.name + ".pt"), MODELS_DIR / (p.name + ".zip")]
    elif p.suffix not in (".pt", ".zip"):  # a path without its suffix
        candidates = [p, p.with_name(p.name + ".pt"), p.with_name(p.name + ".zip")]
    else:  # a path is a path
        candidates = [p]
    for c in candidates:
        if c.is_file():
            return c
    looked = ", ".join(str(c) for c in dict.fromkeys(candidates))
    raise FileNotFoundError(f"SB3 model {text!r} not found (looked for {looked}); shipped models: {shipped_models()}")


def convert_zip(zip_path: str | Path, out: str | Path | None = None, route: str | None = None) -> Path:
    """Convert a *trusted* SB3 ``.zip`` (it is unpickled) to the safe format: ``out`` (default:
    the zip's path with ``.pt``) and its JSON, keeping the metadata of the JSON beside the
    zip. Checks that the converted agent gives identical actions; returns ``out``."""
    zip_path = Path(zip_path)
    model = load_zip(zip_path)
    meta = read_metadata(zip_path)
    out = save_agent(model, out or zip_path.with_suffix(".pt"), meta, route or meta.get("route"))
    converted = SB3Policy(model=out)
    obs = _sample_observations(model.observation_space, 256)
    before, after = model.predict(obs, deterministic=True)[0], converted.model.predict(obs, deterministic=True)[0]
    fast = _NumpyMLP.from_policy(model.policy)
    same_fast = fast is None or (converted._forward is not None and np.array_equal(fast(obs), converted._forward(obs)))
    if not (np.array_equal(before, after) and same_fast):
        raise ValueError(f"converted agent {out} does not give the actions of {zip_path}")
    return out


class _NumpyMLP:
    """The deterministic action of an SB3 MLP actor, as NumPy matrix products."""

    def __init__(self, layers: list, squash: bool, low: np.ndarray, high: np.ndarray, pre=None) -> None:
        self.pre = pre  # the features extractor's numpy_forward (None: flatten)
        self.layers = layers  # [(W (in, out), b) | "tanh" | "relu"]
        self.squash = squash
        self.low, self.high = low, high

    def packed(self) -> PackedMLP | None:
        """These layers as one numba kernel for one flat observation (:class:`policies.mlp_kernel.PackedMLP`,
        this class its reference); None with a features extractor or layers it does not pack."""
        if self.pre is not None:
            return None
        return PackedMLP.from_layers(self.layers, self.squash, self.low, self.high)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        x = x.reshape(len(x), -1) if self.pre is None else self.pre(x)
        for layer in self.layers:
            if layer == "tanh":
                x = np.tanh(x)
            elif layer == "relu":
                x = np.maximum(x, 0.0)
            else:
                w, b = layer
                x = x @ w + b
        if self.squash:  # SAC: tanh-squashed, then rescaled from [-1, 1] to the bounds
            x = self.low + 0.5 * (np.tanh(x) + 1.0) * (self.high - self.low)
        return np.clip(x, self.low, self.high)

    @staticmethod
    def from_policy(policy: Any) -> _NumpyMLP | None:
        """The NumPy map of an SB3 policy's deterministic action; None if it is not a plain MLP."""
        import torch.nn as nn
        from stable_baselines3.common.torch_layers import FlattenExtractor

        def pre_of(extractor):
            """(ok, numpy map): flatten, or an extractor's own ``numpy_forward``."""
            if isinstance(extractor, FlattenExtractor):
                return True, None
            fn = getattr(extractor, "numpy_forward", None)
            return (fn is not None), fn

        def convert(modules) -> list | None:
            out = []
            for m in modules:
                if isinstance(m, nn.Linear):
                    out.append(
                        (
                            m.weight.detach().cpu().numpy().T.astype(np.float32).copy(),
                            m.bias.detach().cpu().numpy().astype(np.float32).copy(),
                        )
                    )
                elif isinstance(m, nn.Tanh):
                    out.append("tanh")
                elif isinstance(m, nn.ReLU):
                    out.append("relu")
                elif isinstance(m, (nn.Identity, nn.Flatten)):
                    continue
                elif isinstance(m, nn.Sequential):
                    sub = convert(list(m))
                    if sub is None:
                        return None
                    out += sub
                else:
                    return None
            return out

        low = policy.action_space.low.astype(np.float32)
        high = policy.action_space.high.astype(np.float32)
        try:
            if hasattr(getattr(policy, "actor", None), "mu"):  # SAC: latent_pi -> mu -> tanh squash
                actor = policy.actor
                ok, pre = pre_of(actor.features_extractor)
                if not ok or getattr(actor, "use_sde", False):
                    return None
                layers = convert([actor.latent_pi, actor.mu])
                return None if layers is None else _NumpyMLP(layers, True, low, high, pre)
            if hasattr(policy, "mlp_extractor") and hasattr(policy, "action_net"):  # PPO / A2C
                ok, pre = pre_of(policy.pi_features_extractor)
                if not ok or getattr(policy, "use_sde", False) or getattr(policy, "squash_output", False):
                    return None
                layers = convert([policy.mlp_extractor.policy_net, policy.action_net])
                return None if layers is None else _NumpyMLP(layers, False, low, high, pre)
        except AttributeError:
            return None
        return None


class _Plan(NamedTuple):
    """A compiled decision planned for one config object (:meth:`SB3Policy._act`; ``reset``
    and the options' setters clear it): ``decide(decision)`` and the kernel that decides
    (the generic decision kernel, or the network's :class:`ConstantKernels`)."""

    config: SLASSConfig
    decide: Callable[[Decision], np.ndarray]
    kernel: object


def _kernels_of_plan(k: int, shared: bool, projection: tuple | None, approach: bool) -> tuple[str, ...]:
    """The constant kernels a plan of :func:`_constants_decision` may call (for ``ready``)."""
    if k == 1:  # a stopped robot's decision (the episode's end) runs on the generic kernel
        return ("direct",)
    directions, decision = ("rows", "rows_decision") if shared else ("directions_stopped", "decision")
    if projection is None:
        return (directions,)
    return (directions, decision) if approach else (decision,)


def _constants_decision(
    policy: SB3Policy, kernels: ConstantKernels, k: int, shared: bool, projection: tuple | None, approach: bool
):
    """:meth:`SB3Policy._act`'s compiled decision on the network compiled with its weights as constants
    (:mod:`policies.mlp_constants`: the same bits, fewer arrays through the call), as a
    closure of everything it reads but the decision (each name looked up or array passed
    costs, right after an env step: the module docstring's figures). A central agent reads
    the observation, a shared one the per-robot observations (at K = 1, the one robot's
    observation through the central kernels: a network of two outputs is both)."""
    empty, shape = np.empty, (k, 2)
    if k == 1:  # no projection, no slots
        ndarray, f32 = np.ndarray, _F32
        # the compiled ``directions`` of any float32 (D,) observation, called without numba's
        # dispatcher, which would only find this version again from the arguments' types
        # (the observation's class, dtype and ndim are checked here; the result is made here)
        directions, params, layout = kernels.direct_directions, kernels.net.params, kernels.net.layout

        def decide_one(decision: Decision) -> np.ndarray:
            if shared:
                per_robot = decision.agent_observations
                if len(per_robot) != 1:
                    raise ValueError(f"agent_observations must be one per robot (1), got {len(per_robot)}")
                x = per_robot[0]
            else:
                x = decision.observation
            if x.__class__ is not ndarray or x.dtype is not f32 or x.ndim != 1:
                x = np.asarray(x, dtype=np.float32).reshape(-1)
            stopped = decision.stopped  # a bool (1,) array (Decision checks it)
            if stopped[0]:  # zero, but the network runs (a bad observation raises as on every path)
                return central_directions(x, params, layout, stopped)
            out = empty(shape)
            directions(x, out)
            return out

        return decide_one

    kernel_directions, kernel_decision = kernels.directions_stopped, kernels.decision
    if shared:  # the network on each robot's row
        kernel_directions, kernel_decision = kernels.rows, kernels.rows_decision

    def directions(x: np.ndarray, stopped: np.ndarray) -> np.ndarray:
        out = empty(shape)
        kernel_directions(x, stopped, out)
        return out

    def decision(x: np.ndarray, stopped: np.ndarray, robots: np.ndarray, *projection) -> tuple:
        out = empty(shape)
        return out, kernel_decision(x, stopped, robots, out, *projection)

    return _team_decision(policy, k, shared, projection, approach, directions, decision)


def _team_decision(
    policy: SB3Policy,
    k: int,
    shared: bool,
    projection: tuple | None,
    approach: bool,
    directions: Callable[..., np.ndarray],
    decision_of: Callable[..., tuple],
) -> Callable[[Decision], np.ndarray]:
    """The NumPy path of :meth:`SB3Policy._act` for a team in compiled calls, as a closure:
    ``directions(x, stopped)`` the network's (K, 2) directions (stopped robots zero),
    ``decision_of(x, stopped, robots, *projection)`` ``(directions, done)`` with the d_min
    projection's usual case (the generic kernels, or the constant ones). A central agent
    reads the observation, a shared one the (K, D) per-robot observations."""
    ndarray, f32 = np.ndarray, _F32

    def decide(decision: Decision) -> np.ndarray:
        if shared:
            x = np.array(decision.agent_observations)  # (K, D): a few microseconds less than np.stack
            if x.dtype is not f32 or x.ndim != 2:
                x = np.asarray(x, dtype=np.float32).reshape(k, -1)
        else:
            x = decision.observation
            if x.__class__ is not ndarray or x.dtype is not f32 or x.ndim != 1:
                x = np.asarray(x, dtype=np.float32).reshape(-1)
        stopped = decision.stopped  # a bool (K,) array (Decision checks it)
        if approach:
            slots = policy._slots(decision)
            if slots is not None:  # the kernel's directions, the slots, then the projection proper
                return policy._finish(decision, directions(x, stopped), slots)
        if projection is None:
            return directions(x, stopped)
        robots = decision.robot_estimate[0]  # any layout: numba's dispatcher picks the kernel's version
        if robots.__class__ is not ndarray or robots.dtype is not _F64:
            robots = np.asarray(robots, dtype=float)
        out, done = decision_of(x, stopped, robots, *projection)
        if not done:  # the controls need the projection proper
            moving = ~stopped & (np.linalg.norm(out, axis=1) > MIN_DIRECTION_NORM)
            out, done = feasible_directions(robots, out, moving, *projection[:3])
        policy.last_feasible = done
        return out

    return decide


class SB3Policy(Policy):
    """A trained SB3 model acting through the :class:`Policy` interface.

    model: a shipped agent's name (``"sac_K2"``), a path (a safe ``.pt`` agent, or a legacy
        ``.zip`` with ``trust=True``), or an SB3 model in memory (evaluation during training).
    path: the same as a name or path given as ``model`` (kept for older scripts).
    deterministic: the mean action (default) or a sample of the stochastic policy (seeded
        through torch's global generator in :meth:`reset`).
    algorithm: of a legacy zip, ``"PPO"``, ``"SAC"``, ...; default: read from the zip.
    route: ``"central"`` or ``"shared"``; default from the agent's JSON, else from the spaces.
    fast: use the NumPy forward pass for deterministic actions (default True).
    kernel: with ``fast``, run a central agent's decision, or a shared agent's whose route is
        recorded as ``"shared"``, as one compiled kernel (default True). ``"constants"``: its
        own network compiled with the weights as constants (:mod:`policies.mlp_constants`:
        each kernel compiles at its first call, 2-5 s once per machine and network, and
        decides a few microseconds sooner); ``"generic"``: the generic kernel
        (:mod:`policies.mlp_kernel`, compiled once for every network); True: ``"constants"``
        for a shipped agent, ``"generic"`` for any other (no compile per checkpoint of a
        sweep or a training run). The two give the same actions bit for bit. False keeps the
        NumPy forward pass, whose float32 sums round differently: the
        same actions to float32 rounding, but an episode's trajectory drifts apart from there
        (``docs/learned`` says which evaluations ran on which path; the NumPy path's
        reproduce with ``kernel=False``).
    project: pass the network's directions through the d_min projection of eq. (12)
        (:func:`policies.projection.project_controls`, on the estimated positions, with
        ``separation_margin``), as the scripted policies do; off by default: the raw
        learned policy, which does not respect d_min by construction.
    separation_margin: the projection's planning margin (m) above d_min (0.5; flocking uses 1).
    approach: near the source, the robots of a team (K >= 2) take approach slots instead
        of the network's directions (:mod:`policies.approach`; the projection, if on,
        applies to the result). MI takes them only for teams larger than the stop ring
        holds by random arrival (K >= 5 with the paper's radius); learned agents crowd
        the ring from K = 4 on (``docs/learned``), so here they apply to every team.
        Off by default.
    trust: allow loading a legacy SB3 ``.zip``, which unpickles (runs) code from the file.
    """

    name = "sb3"
    requires_belief = None  # it reads the observation, whichever belief made it

    def __init__(
        self,
        path: str | Path | None = None,
        deterministic: bool = True,
        algorithm: str | None = None,
        route: str | None = None,
        model: Any = None,
        fast: bool = True,
        kernel: bool | str = True,
        project: bool = False,
        separation_margin: float = 0.5,
        approach: bool = False,
        trust: bool = False,
    ) -> None:
        if isinstance(model, (str, Path)):
            if path is not None:
                raise ValueError("pass the model's name or path once: model= or path=, not both")
            path, model = model, None
        if (path is None) == (model is None):
            raise ValueError("SB3Policy needs model= (a shipped model's name, a .pt/.zip path, or an SB3 model)")
        if model is not None and not hasattr(model, "policy"):
            raise ValueError(f"model must be a shipped model's name, a .pt/.zip path, or an SB3 model, got {model!r}")
        if isinstance(kernel, str) and kernel not in KERNELS:
            raise ValueError(f"kernel must be True, False, 'constants' or 'generic', got {kernel!r}")
        self.deterministic = bool(deterministic)
        self._plan = None  # a compiled decision's (config, ...), see _act
        self.project = project
        self.separation_margin = separation_margin
        self.approach = approach
        self.last_feasible = True
        self.metadata: dict = {}
        self.path: Path | None = None
        if model is None:
            self.path = resolve_model_path(path)
            if self.path.suffix == ".zip":
                if not trust:
                    raise ValueError(UNTRUSTED_ZIP.format(path=self.path))
                model = load_zip(self.path, algorithm)
        if model is not None:  # in memory or a trusted zip
            self.model, self.algorithm = model, type(model).__name__
            net = model.policy
        else:
            net, self.metadata = load_agent(self.path)
            self.model, self.algorithm = net, self.metadata["agent"]["algorithm"]
            if algorithm is not None and str(algorithm).upper() != self.algorithm:
                raise ValueError(f"SB3 agent {self.path} is {self.algorithm}, not {algorithm}")
            route = route or self.metadata["agent"].get("route")
        if route is not None and route not in ROUTES:
            raise ValueError(f"route must be one of {ROUTES}, got {route!r}")
        self.route = route
        if route == "shared" and self.metadata:  # the per-robot layout it was trained on (before 0.2: "indexed")
            trained = self.metadata.get("train_env_config") or {}
            self.requires_agent_observation = trained.get("agent_observation", "indexed")
        # a model in memory (a zip, or during training) has no record: it runs on the episode's layout
        self.obs_shape = tuple(net.observation_space.shape)
        self.act_shape = tuple(net.action_space.shape)
        self._space = net.observation_space, net.action_space
        self._forward = _NumpyMLP.from_policy(net) if (fast and self.deterministic) else None
        if self._forward is not None and not self._forward_matches():
            self._forward = None
        # the fused kernel: one observation of a central agent, or each robot's row of a shared one
        self._kernel = self._forward.packed() if (self._forward is not None and kernel) else None
        if self._kernel is not None and not self._kernel_matches():
            self._kernel = None
        # which compiled kernels: a shipped agent's own network compiled with the weights as
        # constants by default (the same bits; each kernel compiled at its first call, once per
        # machine and network), see _act
        if self._kernel is None:
            self._kernel_kind = None
        elif isinstance(kernel, str):
            self._kernel_kind = kernel
        else:  # True: a shipped agent's own network compiled
            shipped = self.path is not None and self.path.resolve().parent == MODELS_DIR
            self._kernel_kind = "constants" if shipped else "generic"
        self._constants = self._constant_kernels()
        self._checked: dict = {}
        self._route_config, self._route = None, None  # the last config's route (_route_of)
        self.config = None

    # ------------------------------------------------------------------ options
    # the compiled decision's plan holds them: setting one plans the next decision again
    @property
    def project(self) -> bool:
        return self._project

    @project.setter
    def project(self, value: bool) -> None:
        self._project, self._plan = bool(value), None

    @property
    def separation_margin(self) -> float:
        return self._separation_margin

    @separation_margin.setter
    def separation_margin(self, value: float) -> None:
        self._separation_margin, self._plan = real_option("separation_margin", value, 0.0), None

    @property
    def approach(self) -> bool:
        return self._approach

    @approach.setter
    def approach(self, value: bool) -> None:
        self._approach, self._plan = bool(value), None

    # ------------------------------------------------------------------ Policy API
    def describe(self) -> dict:
        return {
            "name": self.name,
            "path": None if self.path is None else str(self.path),
            "algorithm": self.algorithm,
            "route": self.route,
            "deterministic": self.deterministic,
            "project": self.project,
            # the margin changes the decisions: a sweep keeps trials of two margins apart
            "separation_margin": self.separation_margin if self.project else None,
            "num_robots": self.metadata.get("num_robots"),
            # the compiled decision agrees with the NumPy pass to float32 rounding only, so
            # trials of the two are kept apart (a resumed sweep never mixes them)
            "kernel": self._kernel is not None,
            # a shared agent's decisions ran on the NumPy path before its kernel: its kernel's trials are kept apart
            **({"shared_kernel": True} if self._kernel is not None and self.route == "shared" else {}),
            # approach slots (only when on: the trials recorded before the option keep their identity)
            **({"approach": True} if self.approach else {}),
        }

    def check(self, config: SLASSConfig) -> None:
        """``ValueError`` if the model does not fit episodes of ``config`` (another K)."""
        super().check(config)
        self._check(config)

    def reset(self, config: SLASSConfig, seed: int | None = None) -> None:
        super().reset(config, seed)
        self._plan = None
        if not self.deterministic and seed is not None:
            import torch

            torch.manual_seed(int(seed) % (2**63))

    def act(self, decision: Decision) -> np.ndarray:
        """:meth:`Policy.act`. A compiled decision (central, or shared) of the config object it
        was planned for, its cycle not gone back, needs none of the base class's checks: it
        goes straight to the kernel (a few microseconds less a decision)."""
        plan = self._plan  # (config, decide, kernel), indexed: a little sooner than by name
        if plan is not None and decision.config is plan[0] and decision.cycle >= self._last_cycle:
            self._last_cycle = decision.cycle
            return plan[1](decision)
        return super().act(decision)

    def _act(self, decision: Decision) -> np.ndarray:
        cfg = decision.config
        route = self._route if cfg is self._route_config else self._route_of(cfg)
        if self._kernel is not None and (route == "central" or self.route == "shared"):
            k, margin = cfg.num_robots, self.separation_margin
            projection = (cfg.d_min, cfg.step_length, margin, MIN_DIRECTION_NORM) if self.project and k > 1 else None
            # the decision's plan for this config (reset clears it; act reuses it)
            approach = self.approach and k > 1
            constants, shared = self._constants, route == "shared"
            if constants is not None and (shared or constants.num_robots == k):
                if constants.ready(_kernels_of_plan(k, shared, projection, approach)):
                    decide = _constants_decision(self, constants, k, shared, projection, approach)
                    self._plan = _Plan(cfg, decide, constants)
                    return decide(decision)
                warnings.warn(STALE_KERNELS, RuntimeWarning, stacklevel=3)
                self._constants, self._kernel_kind = None, "generic"
            directions_of, decision_of = (
                (shared_directions, shared_decision) if shared else (central_directions, central_decision)
            )
            params, layout = self._kernel.params, self._kernel.layout
            decide = _team_decision(
                self,
                k,
                shared,
                projection,
                approach,
                lambda x, stopped: directions_of(x, params, layout, stopped),
                lambda x, stopped, robots, *args: decision_of(x, params, layout, stopped, robots, *args),
            )
            self._plan = _Plan(cfg, decide, decision_of)
            return decide(decision)
        slots = self._slots(decision) if self.approach and cfg.num_robots > 1 else None
        k = cfg.num_robots
        if route == "central":
            obs = np.asarray(decision.observation, dtype=np.float32).reshape(1, -1)
            directions = self._predict(obs).reshape(k, 2)
        else:
            obs = np.stack([np.asarray(o, dtype=np.float32) for o in decision.agent_observations])
            directions = self._predict(obs).reshape(k, 2)
        directions = np.array(directions, dtype=float)
        directions[np.asarray(decision.stopped, dtype=bool)] = 0.0
        return self._finish(decision, directions, slots)

    # ------------------------------------------------------------------ internals
    def __getstate__(self) -> dict:
        """Pickled without the decision's plan (a cache of the episode's config, rebuilt at
        the next decision; a plan's closure does not pickle) and without the constant
        kernels (rebuilt on loading: numba's cache is not carried by a pickled kernel)."""
        state = self.__dict__.copy()
        state["_plan"], state["_constants"] = None, None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._constants = self._constant_kernels()

    def _constant_kernels(self) -> ConstantKernels | None:
        """The network's constant kernels when ``kernel`` chose them (None for a network
        :func:`policies.mlp_constants.constant_kernels` does not compile)."""
        return constant_kernels(self._kernel) if self._kernel_kind == "constants" else None

    def _slots(self, decision: Decision) -> tuple | None:
        """(robot estimates, source estimate, its spread) when a moving robot may be in the
        approach zone (:func:`policies.approach.near_the_zone`), else None: the slots cost
        only near the source (and the robot estimates only once the source is known well)."""
        cfg = decision.config
        source, source_cov = decision.source_estimate
        spread = math.sqrt(float(source_cov[0, 0]) + float(source_cov[1, 1]))  # sqrt(trace), np.trace's bits
        if not spread < cfg.d_min:
            return None
        robots = decision.robot_estimate[0]
        if near_the_zone(robots, source, spread, decision.stopped, cfg.stop_radius, cfg.d_min, cfg.step_length):
            return robots, source, spread
        return None

    def _finish(self, decision: Decision, directions: np.ndarray, slots: tuple | None) -> np.ndarray:
        """The network's ``directions (K, 2)`` (stopped robots zero): the robots in the approach
        zone head for their slots (``slots``: the estimates of :meth:`_slots`), then the d_min
        projection (``project``)."""
        cfg, k = decision.config, decision.config.num_robots
        stopped = np.asarray(decision.stopped, dtype=bool)
        robots = None
        if slots is not None:  # policies.approach
            robots, source, spread = slots
            slot_dirs, in_zone = approach_directions(
                robots, source, spread, stopped, cfg.stop_radius, cfg.d_min, cfg.step_length
            )
            directions = np.where(in_zone[:, None], slot_dirs, directions)
        if self.project and k > 1:
            moving = ~stopped & (np.linalg.norm(directions, axis=1) > MIN_DIRECTION_NORM)
            if robots is None:
                robots = decision.robot_estimate[0]
            directions, self.last_feasible = feasible_directions(
                robots, directions, moving, cfg.d_min, cfg.step_length, margin=self.separation_margin
            )
        return directions

    def _predict(self, obs: np.ndarray) -> np.ndarray:
        if self._forward is not None:
            return self._forward(obs)
        action, _ = self.model.predict(obs, deterministic=self.deterministic)
        return np.clip(action, self._space[1].low, self._space[1].high)

    def _forward_matches(self) -> bool:
        obs = _sample_observations(self._space[0], 8)
        expected, _ = self.model.predict(obs, deterministic=True)
        return bool(np.allclose(self._forward(obs), expected, atol=1e-4))

    def _kernel_matches(self) -> bool:
        """The kernel gives the NumPy pass's actions (to float32 rounding) on sample observations."""
        obs = _sample_observations(self._space[0], 8)
        one = np.stack([self._kernel.forward(o) for o in obs])
        return bool(np.allclose(one, self._forward(obs), rtol=1e-5, atol=1e-5))

    def _route_of(self, config: SLASSConfig) -> str:
        """:meth:`_check`'s route, remembered for the config object (a decision's, the same all episode)."""
        route = self._check(config)
        self._route_config, self._route = config, route
        return route

    def _check(self, config) -> str:
        """The route for episodes of ``config``; ``ValueError`` if the model's spaces do not fit."""
        key = (config.num_robots, tuple(config.area), config.agent_observation)
        if key in self._checked:
            return self._checked[key]
        from slass_env.envs.gym_env import SLASSEnv
        from slass_env.envs.pz_env import SLASSParallelEnv

        k = config.num_robots
        central_obs = SLASSEnv(config=config).observation_space.shape
        shared_obs = SLASSParallelEnv(config=config).observation_space("robot_0").shape
        fits = {"central": (tuple(central_obs), (2 * k,)), "shared": (tuple(shared_obs), (2,))}
        mine = (self.obs_shape, self.act_shape)
        routes = [self.route] if self.route is not None else [r for r in ROUTES if fits[r] == mine]
        if not routes or fits[routes[0]] != mine:
            trained = self.metadata.get("num_robots")
            trained_txt = f" (trained for K = {trained})" if trained is not None else ""
            route_txt = f"{self.route} " if self.route else ""
            raise ValueError(
                f"SB3 model {self.path or '<in memory>'}{trained_txt} does not fit this episode's K = {k}: the "
                f"{route_txt}model has observation shape {self.obs_shape} and action shape {self.act_shape}, "
                f"but K = {k} "
                f"needs {fits['central'][0]} / {fits['central'][1]} (central) or {fits['shared'][0]} / "
                f"{fits['shared'][1]} (shared per robot)"
            )
        self._checked[key] = routes[0]
        return routes[0]


def _sample_observations(space: Any, n: int) -> np.ndarray:
    """``n`` observations drawn uniformly within ``space``'s bounds (clipped to [-3, 3])."""
    low, high = np.maximum(space.low, -3.0), np.minimum(space.high, 3.0)
    return np.random.default_rng(0).uniform(low, high, size=(n, *space.shape)).astype(np.float32)
