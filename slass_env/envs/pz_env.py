"""PettingZoo adapter: one agent per robot (``slass_env.parallel_env`` and ``slass_env.env``)."""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from numpy.typing import ArrayLike
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from ..model.checks import check_array
from ..model.config import SLASSConfig
from ..model.episode import check_options
from .adapter import CoreAdapter

#: How the reward is shared among the agents.
REWARD_SHARING = ("team", "individual")


class SLASSParallelEnv(CoreAdapter, ParallelEnv):
    """## Description

    The SLASS task of :class:`slass_env.SLASSEnv` with one agent per robot, agents
    ``robot_0 ... robot_{K-1}``. The belief stays centralised (the paper's central robot
    runs the filter); each agent observes its own view of it.

    ## Action space (per agent)

    ``Box(-1, 1, (2,), float32)``: the robot's direction; it moves ``step_length`` along
    it (||c|| = 1) with control error; norm below 1e-8 means stay. A missing agent in the
    action dict stays put. An unknown agent name, or a NaN, inf or wrong-shape action,
    raises ``ValueError`` and changes nothing.

    ## Observation space (per agent)

    ``Box(low, high, (11 + 3(K-1) + K,), float32)``, from the belief only (L = 75 m, the
    half side of the area; D = 212 m, its diagonal):

    | entries          | size     | bounds   | meaning                                                 |
    |------------------|----------|----------|---------------------------------------------------------|
    | own_estimate     | 2        | [-2, 2]  | own estimated (x, y), (x - centre) / L                  |
    | own_std          | 2        | [0, 1]   | std of the own estimate along x and y, / L              |
    | source_relative  | 2        | [-3, 3]  | source estimate minus own estimate, / L                 |
    | source_cov       | 3        | [-1, 1]  | source estimate (std_x / L, std_y / L, correlation)     |
    | source_range     | 1        | [-1, 2]  | latest measured source range to this robot, / D         |
    | robot_ranges     | K-1      | [-1, 2]  | latest measured ranges to the other robots, / D         |
    | others_relative  | 2(K-1)   | [-3, 3]  | other robots' estimates minus own estimate, / L         |
    | stopped          | K        | [0, 1]   | stopped flags: own first, then the others in order      |
    | time_left        | 1        | [0, 1]   | remaining cycles / max_cycles                           |

    With ``agent_observation="neighbours"`` the layout is ``Box(low, high, (32,), float32)``
    for every K (one policy for teams of any size, invariant to the others' order): own
    estimate, own std, source relative, source cov, source range (as above, 10 entries),
    own stopped flag, time left, then the ``MAX_NEIGHBOURS = 4`` nearest others by
    estimated distance, nearest first: their relative estimates (8, [-3, 3]), measured
    ranges (4, [-1, 2]), stopped flags (4) and presence flags (4; 0 pads a team of fewer
    than 5). ``env.unwrapped.observation_table()`` prints the table with exact indices.

    With ``decentralised=True`` (``docs/decentralised.md``) every agent's observation comes
    from its own RBPF, fed by the messages it heard: its estimates of itself, of the others
    and of the source are its own, and the others' stopped flags those it was told.

    ## Stopped robots

    A robot within ``stop_radius`` stops moving but keeps measuring (section IV); with
    ``stop_rule="belief"``, a robot the belief puts within ``stop_radius`` with
    probability >= ``stop_confidence`` (see :class:`slass_env.SLASSEnv`). It
    stays in ``env.agents`` until the episode ends: it keeps observing and receiving the
    reward, its actions are ignored (its ``stopped`` flag tells a policy so). Every agent
    is present from reset to the end, which is what SuperSuit's vector-env conversion for
    shared-parameter training needs.

    ## Rewards

    ``reward_sharing="team"`` (default): every agent gets the team reward of
    :class:`slass_env.SLASSEnv`. ``"individual"``: agent k gets
    ``reward_progress * (d_k(n-1) - d_k(n)) + reward_success`` on the cycle it stops truly
    within ``stop_radius`` ``- reward_separation * #its pairs closer than d_min -
    reward_time + reward_estimate * (e(n-1) - e(n))`` (e: the team belief's source error,
    as in the team reward). Python floats.

    ## Episode end

    All agents terminate together when every robot has stopped (a success when every robot
    is truly within ``stop_radius``; under ``stop_rule="belief"`` a robot stopped outside
    it makes it a failure, ``success`` False); all are truncated after ``max_cycles``
    cycles. ``agents`` is then empty.

    ## Info (per agent)

    The info table of :class:`slass_env.SLASSEnv` (ground truth; the same keys on every
    step, reset included, every value with a dtype and a fixed shape;
    ``is_success`` on every step; ``stop_probability`` under ``stop_rule="belief"``), one
    dict per agent, plus ``distance`` (float), the agent's own true distance to the source.
    The env exposes ``true_robot_positions``, ``true_source_position`` and ``belief`` as
    the Gymnasium env.

    ## State

    ``state()`` is the centralised observation of :class:`slass_env.SLASSEnv`, in
    ``state_space``, for centralised critics. ``observation_spaces`` / ``action_spaces``
    are the per-agent dicts.

    ## Arguments

    Every :class:`slass_env.SLASSConfig` field as a keyword (or ``config=``), including
    ``source_position="random"``; ``reward_sharing`` (``"team"`` or ``"individual"``, an
    argument of this env only); ``render_mode`` in ``{None, "rgb_array", "human"}``.
    ``reset(seed, options)`` takes the per-episode ``source_position`` / ``robot_starts``
    overrides of :class:`slass_env.SLASSEnv`.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10, "name": "slass_v0", "is_parallelizable": True}

    def __init__(
        self,
        render_mode: str | None = None,
        config: SLASSConfig | None = None,
        reward_sharing: str = "team",
        **config_fields: Any,
    ) -> None:
        if reward_sharing not in REWARD_SHARING:
            raise ValueError(f"reward_sharing must be one of {REWARD_SHARING}, got {reward_sharing!r}")
        self.reward_sharing = reward_sharing
        self._setup(render_mode, config, config_fields)
        k = self.config.num_robots
        self.possible_agents = [f"robot_{i}" for i in range(k)]
        self.agents: list[str] = []
        low, high = self.core.obs_builder.agent_bounds
        self._observation_spaces = {a: spaces.Box(low, high, dtype=np.float32) for a in self.possible_agents}
        self._action_spaces = {a: spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32) for a in self.possible_agents}
        self.observation_spaces = dict(self._observation_spaces)
        self.action_spaces = dict(self._action_spaces)
        low, high = self.core.obs_builder.global_bounds
        self.state_space = spaces.Box(low, high, dtype=np.float32)
        # created at the first reset, as gymnasium.Env does: copies of a fresh env (SuperSuit
        # clones one with cloudpickle) then draw independent episodes
        self.np_random: np.random.Generator | None = None

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def observation_table(self) -> str:
        """A markdown table of the per-agent observation, with exact indices."""
        return self.core.obs_builder.table(self.core.obs_builder.agent_blocks)

    def state(self) -> np.ndarray:
        """The centralised observation of :class:`slass_env.SLASSEnv` (for centralised critics)."""
        if self.core.world is None:
            raise RuntimeError("call reset() before state()")
        return self.core.centralised_observation()

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        options = check_options(self.config, options, warn=True)  # a bad option changes nothing
        if seed is not None or self.np_random is None:
            self.np_random, _ = seeding.np_random(seed)
        self.core.reset(cast(np.random.Generator, self.np_random), options)
        self.agents = list(self.possible_agents)
        if self.render_mode == "human":
            self.render()
        return self._observations(), self._infos()

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        directions = self._check_actions(actions)  # the core refuses a step before reset or after the end
        out = self.core.step(directions)
        if self.reward_sharing == "team":
            rewards = {a: out.team_reward for a in self.agents}
        else:
            rewards = {a: float(out.robot_rewards[i]) for i, a in enumerate(self.agents)}
        terminations = {a: out.terminated for a in self.agents}
        truncations = {a: out.truncated for a in self.agents}
        observations, infos = self._observations(), self._infos()
        if out.terminated or out.truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _check_actions(self, actions: object) -> np.ndarray:
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> (2,) direction, got {type(actions).__name__}")
        unknown = sorted(set(actions) - set(self.possible_agents), key=repr)  # keys of any type sort
        if unknown:
            raise ValueError(f"unknown agent(s) in actions: {unknown}; agents are {self.possible_agents}")
        directions = np.zeros((self.config.num_robots, 2))
        for i, agent in enumerate(self.possible_agents):
            if agent not in actions or actions[agent] is None:
                continue
            directions[i] = self.check_action(agent, actions[agent])
        return directions

    def check_action(self, agent: str, action: ArrayLike) -> np.ndarray:
        """``agent``'s action as a (2,) float direction, or a ``ValueError`` naming the agent."""
        if agent not in self._action_spaces:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return check_array(f"action of {agent}", action, (2,))

    def _observations(self) -> dict:
        return dict(zip(self.possible_agents, self.core.agent_observations()))

    def _infos(self) -> dict:
        base = self.core.info()
        infos = {}
        for i, agent in enumerate(self.possible_agents):
            info = {key: (v.copy() if isinstance(v, np.ndarray) else v) for key, v in base.items()}
            info["distance"] = base["distances"][i]
            infos[agent] = info
        return infos

    def render(self) -> np.ndarray | None:
        return None if self._renderer is None else self._draw()


def parallel_env(
    render_mode: str | None = None, reward_sharing: str = "team", **config_fields: Any
) -> SLASSParallelEnv:
    """The PettingZoo parallel env; keywords are :class:`SLASSConfig` fields."""
    return SLASSParallelEnv(render_mode=render_mode, reward_sharing=reward_sharing, **config_fields)


class _CheckedParallelToAEC(parallel_to_aec_wrapper):
    """PettingZoo's parallel -> AEC conversion, checking each action at the step of the
    agent that gives it: a bad action raises there, naming that agent, and is not
    buffered, so the env stays usable (the agent may step again with a valid action)."""

    def step(self, action: ArrayLike | None) -> None:
        agent = self.agent_selection
        if action is not None and not (self.terminations.get(agent) or self.truncations.get(agent)):
            self.env.check_action(agent, action)
        super().step(action)


def env(render_mode: str | None = None, reward_sharing: str = "team", **config_fields: Any) -> AECEnv:
    """The AEC form of :func:`parallel_env` (order-enforcing; actions checked per agent step)."""
    par = parallel_env(render_mode=render_mode, reward_sharing=reward_sharing, **config_fields)
    return OrderEnforcingWrapper(_CheckedParallelToAEC(par))
