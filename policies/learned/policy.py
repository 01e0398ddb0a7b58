"""A Stable-Baselines3 agent as a :class:`policies.base.Policy` (``policies.make("sb3", model=...)``).

Two kinds of agent, told apart by their ``route`` (or, without one, by the shapes of their
spaces):

- ``"central"``: trained on the Gymnasium env ``SLASS-v0``; it reads
  ``decision.observation`` and returns the flattened ``(2K,)`` directions.
- ``"shared"``: one network shared by every robot, trained on the PettingZoo parallel env
  through SuperSuit; it reads ``decision.agent_observations`` one robot at a time (as a
  batch) and returns one ``(2,)`` direction per robot.

``model`` is the name of a shipped agent (:mod:`policies.learned.names`), a path, or an SB3
model in memory. Agent files are of the safe format of :mod:`policies.learned.format`
(loading runs no code from them); a legacy SB3 ``.zip`` unpickles code, so it loads only with
``trust=True``, and :func:`policies.learned.convert.convert_zip` turns a trusted one into the safe format.

How a decision is computed (deterministic agents): a plain MLP's weights are copied at load
time into the NumPy reference (:mod:`policies.learned.reference`, checked against SB3's
``predict``) and packed into the compiled kernel (:mod:`policies.learned.kernel`, checked
against the reference), which runs the network and the d_min projection's usual case in one
call. ``kernel=False`` keeps the NumPy reference (the same actions to float32 rounding, so an
episode drifts apart from the kernel's). A network that is not a plain MLP, or a stochastic
agent, runs through SB3's ``predict``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np

from slass_env.model.config import SLASSConfig

from ..base import Decision, Policy
from ..options import real_option
from .decision import MIN_DIRECTION_NORM, Plan, approach_slots, finish, team_decision
from .format import UNTRUSTED_ZIP, load_agent, load_zip
from .kernel import central_decision, central_directions, shared_decision, shared_directions
from .names import resolve_model_path
from .reference import NumpyMLP, sample_observations

ROUTES = ("central", "shared")


class SB3Policy(Policy):
    """A trained SB3 agent acting through the :class:`Policy` interface.

    model: a shipped agent's name (``"ppo_campaign_K3"``), a path (a safe ``.pt`` agent, or a legacy
        ``.zip`` with ``trust=True``), or an SB3 model in memory (evaluation during training).
    deterministic: the mean action (default) or a sample of the stochastic policy (seeded
        through torch's global generator in :meth:`reset`).
    algorithm: of a legacy zip, ``"PPO"``, ``"SAC"``, ...; default: read from the zip.
    route: ``"central"`` or ``"shared"``; default from the agent's JSON, else from the spaces.
    kernel: a plain MLP decides in the compiled kernel (default True) or, with False, in its
        NumPy reference (the same actions to float32 rounding; the evaluations recorded as
        ``+numpy`` ran on it).
    project: pass the network's directions through the d_min projection of eq. (12)
        (:func:`policies.projection.feasible_directions`, on the estimated positions, with
        ``separation_margin``), as the scripted policies do; off by default: the raw
        learned policy, which does not respect d_min by construction.
    separation_margin: the projection's planning margin (m) above d_min (0.5; flocking uses 1).
    approach: near the source, the robots of a team (K >= 2) take approach slots instead
        of the network's directions (:mod:`policies.approach`; the projection, if on,
        applies to the result). Off by default.
    trust: allow loading a legacy SB3 ``.zip``, which unpickles (runs) code from the file.
    """

    name = "sb3"
    requires_belief = None  # it reads the observation, whichever belief made it

    def __init__(
        self,
        model: Any = None,
        deterministic: bool = True,
        algorithm: str | None = None,
        route: str | None = None,
        kernel: bool = True,
        project: bool = False,
        separation_margin: float = 0.5,
        approach: bool = False,
        trust: bool = False,
    ) -> None:
        if model is None or not (isinstance(model, (str, Path)) or hasattr(model, "policy")):
            raise ValueError(f"model must be a shipped agent's name, a .pt/.zip path, or an SB3 model, got {model!r}")
        if not isinstance(kernel, bool):
            raise ValueError(
                f"kernel must be True (the compiled kernel) or False (its NumPy reference), got {kernel!r}"
            )
        self.deterministic = bool(deterministic)
        self._plan: Plan | None = None  # a compiled decision's (config, decide), see _act
        self.project = project
        self.separation_margin = separation_margin
        self.approach = approach
        self.last_feasible = True
        self.metadata: dict = {}
        self.path: Path | None = None
        if isinstance(model, (str, Path)):
            self.path = resolve_model_path(model)
            model = None
            if self.path.suffix == ".zip":
                if not trust:
                    raise ValueError(UNTRUSTED_ZIP.format(path=self.path))
                model = load_zip(self.path, algorithm)
        if model is not None:  # in memory or a trusted zip
            self.model, self.algorithm = model, type(model).__name__
            net = model.policy
        else:
            net, self.metadata = load_agent(cast(Path, self.path))  # no model: a path was given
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
        self._forward = NumpyMLP.from_policy(net) if self.deterministic else None
        if self._forward is not None and not self._forward_matches():
            self._forward = None
        # the compiled kernel: one observation of a central agent, or each robot's row of a shared one
        self._kernel = self._forward.packed() if (self._forward is not None and kernel) else None
        if self._kernel is not None and not self._kernel_matches():
            self._kernel = None
        self._checked: dict = {}
        # the last config's route (_route_of)
        self._route_config: SLASSConfig | None = None
        self._route: str | None = None
        self.config = None  # type: ignore[assignment]  # set by reset()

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
            shared = route == "shared"
            directions_of, decision_of = (
                (shared_directions, shared_decision) if shared else (central_directions, central_decision)
            )
            params, layout = self._kernel.params, self._kernel.layout
            decide = team_decision(
                self._report,
                k,
                shared,
                projection,
                approach,
                lambda x, stopped: directions_of(x, params, layout, stopped),
                lambda x, stopped, robots, *args: decision_of(x, params, layout, stopped, robots, *args),
            )
            self._plan = Plan(cfg, decide, decision_of)
            return decide(decision)
        slots = approach_slots(decision) if self.approach and cfg.num_robots > 1 else None
        k = cfg.num_robots
        if route == "central":
            obs = np.asarray(decision.observation, dtype=np.float32).reshape(1, -1)
            directions = self._predict(obs).reshape(k, 2)
        else:
            obs = np.stack([np.asarray(o, dtype=np.float32) for o in decision.agent_observations])
            directions = self._predict(obs).reshape(k, 2)
        directions = np.array(directions, dtype=float)
        directions[np.asarray(decision.stopped, dtype=bool)] = 0.0
        margin_or_none = self.separation_margin if self.project and cfg.num_robots > 1 else None
        directions, feasible = finish(decision, directions, slots, margin_or_none)
        if feasible is not None:
            self.last_feasible = feasible
        return directions

    # ------------------------------------------------------------------ internals
    def __getstate__(self) -> dict:
        """Pickled without the decision's plan (a cache of the episode's config, rebuilt at
        the next decision; a plan's closure does not pickle)."""
        state = self.__dict__.copy()
        state["_plan"] = None
        return state

    def _report(self, feasible: bool) -> None:
        """The compiled decision's word on whether the projection kept d_min (``last_feasible``)."""
        self.last_feasible = feasible

    def _predict(self, obs: np.ndarray) -> np.ndarray:
        if self._forward is not None:
            return self._forward(obs)
        action, _ = self.model.predict(obs, deterministic=self.deterministic)
        return np.clip(action, self._space[1].low, self._space[1].high)

    def _forward_matches(self) -> bool:
        obs = sample_observations(self._space[0], 8)
        expected, _ = self.model.predict(obs, deterministic=True)
        assert self._forward is not None  # called once it is built
        return bool(np.allclose(self._forward(obs), expected, atol=1e-4))

    def _kernel_matches(self) -> bool:
        """The kernel gives the NumPy pass's actions (to float32 rounding) on sample observations."""
        obs = sample_observations(self._space[0], 8)
        assert self._forward is not None and self._kernel is not None  # called once they are built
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
        from slass_env.task.observation import ObservationBuilder

        k = config.num_robots
        spaces = ObservationBuilder(config)  # the envs' observation spaces, without an env
        central_obs, shared_obs = spaces.global_bounds[0].shape, spaces.agent_bounds[0].shape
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
