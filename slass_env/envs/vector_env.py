"""The native Gymnasium vector env of ``SLASS-v0``: N envs advanced as batched arrays."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from numpy.typing import ArrayLike

from ..belief.decentralised import DecentralisedBelief
from ..belief.registry import belief_view
from ..model.checks import check_array, check_seed
from ..model.config import SLASSConfig
from ..model.episode import check_env_options
from ..task.batched_core import BatchedCore
from .truth import truth_view
from .vector_info import vector_info

if TYPE_CHECKING:
    from ..belief.base import Belief

#: ``options_hook(env_index, seed, options) -> options``: called for every env reset.
OptionsHook = Callable[[int, "int | None", "dict | None"], "dict | None"]


class SLASSVectorEnv(gym.vector.VectorEnv):
    """## Description

    N independent copies of ``SLASS-v0`` (:class:`slass_env.SLASSEnv`) in one process, their
    worlds, measurements and filters advanced as batched arrays (leading axis N) by one
    :class:`~slass_env.task.batched_core.BatchedCore`: the single env is the same core with
    N = 1, so with the same seeds and actions env i gives exactly what a single env (or
    ``gym.make_vec(..., vectorization_mode="sync")``) gives, at a fraction of the cost::

        venv = gym.make_vec("SLASS-v0", num_envs=64, vectorization_mode="vector_entry_point",
                            num_robots=2, num_robot_particles=50, num_source_particles=50)
        obs, info = venv.reset(seed=0)          # env i seeded 0 + i
        obs, reward, terminated, truncated, info = venv.step(venv.action_space.sample())

    ## Spaces

    ``single_action_space = Box(-1, 1, (2K,), float32)``: a direction per robot, flattened
    (as ``SLASS-v0``); ``action_space`` its batch, ``(N, 2K)``. ``single_observation_space``
    is ``SLASS-v0``'s ``Box(low, high, (7K + 3 + K(K-1)/2 + 1 + K,), float32)``;
    ``observation_space`` its batch, ``(N, ...)``. Observations come from the belief only;
    their table is :class:`slass_env.SLASSEnv`'s (``help(slass_env.SLASSEnv)``, or
    ``envs.observation_table()`` with exact indices).

    ``agent_observations()`` gives the PettingZoo env's per-robot observations, ``(N, K,
    D_agent)`` in the config's ``agent_observation`` layout, of the same state (for shared-parameter training); with
    ``record_final_agent_observations = True``, SAME_STEP autoresets keep the ended envs'
    final ones in ``final_agent_observations`` (rows of the ended envs).

    ## Rewards

    Per env, ``SLASS-v0``'s team reward: ``reward_progress * mean_k(d_k(n-1) - d_k(n)) +
    reward_success`` on the cycle the episode succeeds ``- reward_separation * #pairs
    closer than d_min - reward_time + reward_estimate * (e(n-1) - e(n))`` (e the belief's
    source error); ``last_robot_rewards`` (N, K) holds the individual
    rewards of the latest step. 0 for an env on its autoreset step.

    ## Episode end

    As ``SLASS-v0``'s: env i terminates when all its robots have stopped (by the config's
    ``stop_rule``: the true distance, or the belief's ``stop_probability`` >=
    ``stop_confidence`` after the cycle's update), and is truncated after ``max_cycles``
    cycles (no ``TimeLimit``). Its ``success`` is the truth's: every robot stopped within
    ``stop_radius`` of the true source (a belief stop outside it is a failure).

    ## Autoreset

    ``metadata["autoreset_mode"]`` is the mode of the instance (``autoreset_mode=``):

    * ``NEXT_STEP`` (default, Gymnasium 1.x's): after env i ended, the next ``step``
      resets it (its action is ignored, not even checked) and returns the new episode's
      first observation with reward 0, ``terminated = truncated = False``;
    * ``SAME_STEP``: an env that ends is reset in the same step; the returned observation
      is the new episode's, the final one is in ``info["final_obs"]`` (an object array)
      and the final info in ``info["final_info"]`` (masks ``_final_obs``, ``_final_info``);
    * ``DISABLED``: reset ended envs yourself, ``reset(options={"reset_mask": mask})``;
      stepping an ended env raises ``RuntimeError``.

    ## Reset

    ``reset(seed=s)`` seeds env i with ``s + i``; ``seed=[s_0, ..., s_{N-1}]`` (ints or
    None) seeds each. ``options``: one dict for every env (``source_position``,
    ``robot_starts``, and Gymnasium's ``reset_mask``, an (N,) bool array resetting only
    those envs), or a list of N dicts (or None), one per env. ``options_hook(i, seed,
    options) -> options`` (an argument) may rewrite each env's options at every reset,
    autoresets included (e.g. to draw a random source in some episodes). Every option is
    validated, for every env, before anything changes: a bad one raises ``ValueError``
    naming the env and the field. The one exception is ``SAME_STEP``'s autoreset: the hook's
    options for the envs that end are known only after the step that ended them, so a bad
    one raises ``ValueError`` (naming the env) after the batch has stepped, with no env
    reset; ``reset()`` goes on from there.

    ## Info

    Gymnasium's vector convention: each key of ``SLASS-v0``'s info table
    (:class:`slass_env.SLASSEnv`) as a fixed-shape numeric array with a leading env axis and
    a boolean mask ``_key`` of the envs that have it, the same keys on every step, reset
    included: ``cycle``, ``distances`` (N, K), ..., ``is_success`` (N,) (``success``: False
    until an env's episode succeeds), the ``filter_*`` counters (N,) and flags (N, K), and
    with ``stop_rule="belief"`` ``stop_probability`` (N, K). Under ``SAME_STEP`` the ended
    envs' final info is ``info["final_info"]``, with the same keys. Episode statistics for
    training scripts come from Gymnasium's ``RecordEpisodeStatistics`` wrapper
    (``info["episode"]``, masked by ``info["_episode"]``). ``true_robot_positions``,
    ``true_source_position``, ``stopped`` and ``belief(i)`` (a read-only single-env view of
    env i's filter) serve evaluation and scripted policies.

    ## Bad input

    Actions of the wrong shape or dtype, or NaN/inf in the action of an env that steps,
    raise ``ValueError`` naming the field and the env index, and change nothing.

    ## Arguments

    ``num_envs`` (N >= 1); every :class:`slass_env.SLASSConfig` field as a keyword (or
    ``config=SLASSConfig(...)``), both beliefs (``belief="rbpf"`` or ``"two_stage"``);
    ``autoreset_mode`` (an ``AutoresetMode`` or its value, default ``NEXT_STEP``);
    ``options_hook``; ``render_mode`` must be None (render one env with ``SLASS-v0``).

    ## Version history

    * v0 (0.3.0): first release, the vector entry point of ``SLASS-v0``; infos of
      fixed-shape arrays only (TorchRL's ``GymWrapper`` stacks them under ``SAME_STEP`` or
      ``DISABLED``).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        config: SLASSConfig | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        options_hook: OptionsHook | None = None,
        render_mode: str | None = None,
        **config_fields: Any,
    ):
        if config is not None and config_fields:
            raise ValueError(f"pass either config or SLASSConfig fields, not both (got {sorted(config_fields)})")
        if render_mode is not None:
            raise ValueError(f"render_mode must be None for the vector env, got {render_mode!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}") from None
        if config is not None and not isinstance(config, SLASSConfig):
            raise ValueError(f"config must be a SLASSConfig (or its fields as keywords), got {type(config).__name__}")
        self.config = config if config is not None else SLASSConfig.from_kwargs(**config_fields)
        self.core = BatchedCore(self.config, num_envs)
        self.num_envs = self.core.num_envs
        self.autoreset_mode = mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.render_mode = None
        self.options_hook = options_hook
        k = self.config.num_robots
        low, high = self.core.obs_builder.global_bounds
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(2 * k,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._np_randoms: list[np.random.Generator | None] = [None] * self.num_envs
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self.last_robot_rewards = np.zeros((self.num_envs, k))
        #: SAME_STEP: keep the ended envs' final per-robot observations in ``final_agent_observations``
        self.record_final_agent_observations = False
        self.final_agent_observations: np.ndarray | None = None

    # ------------------------------------------------------------------ generators
    @property  # type: ignore[misc]  # read-only: VectorEnv's np_random is settable
    def np_random(self) -> tuple[np.random.Generator, ...]:  # type: ignore[override]  # one per env, as SyncVectorEnv's
        """The envs' generators (as ``SyncVectorEnv.np_random``)."""
        return tuple(self._rng(i) for i in range(self.num_envs))

    def _rng(self, i: int) -> np.random.Generator:
        if self._np_randoms[i] is None:
            self._np_randoms[i], _ = seeding.np_random()
        return cast(np.random.Generator, self._np_randoms[i])

    # ------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict | Sequence | None = None
    ) -> tuple[np.ndarray, dict]:
        n = self.num_envs
        seeds = self._seeds(seed)
        envs, per_env = self._reset_options(options)
        opts: Sequence[dict | None] = [self._hook(i, seeds[i], per_env[j]) for j, i in enumerate(envs)]
        opts = check_env_options(self.config, opts, envs, warn=True)
        if len(envs) < n and self.core.world is None:
            raise RuntimeError("call reset() without a reset_mask first")
        for i in envs:
            if seeds[i] is not None:
                self._np_randoms[i], _ = seeding.np_random(seeds[i])
        rngs = [self._rng(i) for i in envs]
        if len(envs) == n:
            self.core.reset(rngs, opts)
        else:
            self.core.reset_envs(envs, rngs, opts)
        self._autoreset[envs] = False
        self.last_robot_rewards[envs] = 0.0
        mask = np.zeros(n, dtype=bool)
        mask[envs] = True
        return self.core.centralised_observations(), vector_info(self.core.infos(), mask)

    def step(self, actions: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        n = self.num_envs
        resets = (
            [int(i) for i in np.flatnonzero(self._autoreset)] if self.autoreset_mode == AutoresetMode.NEXT_STEP else []
        )
        directions = self._check_actions(actions, resets)
        opts: Sequence[dict | None] = [self._hook(i, None, None) for i in resets]
        opts = check_env_options(self.config, opts, resets)
        out = self.core.step(directions, reset=resets, rngs=[self._rng(i) for i in resets], options=opts)
        self.last_robot_rewards = out.robot_rewards
        done = out.terminated | out.truncated
        obs = self.core.centralised_observations()
        infos = vector_info(self.core.infos(), np.ones(n, dtype=bool))
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            infos = self._reset_ended(np.flatnonzero(done), obs, infos)
            obs = self.core.centralised_observations()
        elif self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset = done
        return obs, out.team_reward, out.terminated, out.truncated, infos

    def _reset_ended(self, ended: np.ndarray, obs: np.ndarray, infos: dict) -> dict:
        """SAME_STEP: the final observations and infos of the ended envs, then their resets."""
        n = self.num_envs
        mask = np.zeros(n, dtype=bool)
        mask[ended] = True
        final_obs = np.full(n, None, dtype=object)
        final_obs[:] = [obs[i] if mask[i] else None for i in range(n)]
        final_info = vector_info(self.core.infos(), mask)
        if self.record_final_agent_observations:
            self.final_agent_observations = self.core.agent_observations()
        envs = [int(i) for i in ended]
        opts: Sequence[dict | None] = [self._hook(i, None, None) for i in envs]
        opts = check_env_options(self.config, opts, envs)
        self.core.reset_envs(envs, [self._rng(i) for i in envs], opts)
        after = vector_info(self.core.infos(), np.ones(n, dtype=bool))
        return {**after, "final_obs": final_obs, "_final_obs": mask, "final_info": final_info, "_final_info": mask}

    # ------------------------------------------------------------------ checks
    def _check_actions(self, actions, ignored: list[int]) -> np.ndarray:
        n, k = self.num_envs, self.config.num_robots
        a = np.asarray(actions)
        hint = " (one action per env: a direction per robot, flattened)"
        if a.dtype == object or a.dtype.kind not in "iuf":
            raise ValueError(f"actions must be a real numeric array of shape ({n}, {2 * k}), got dtype {a.dtype}")
        if a.shape != (n, 2 * k):
            raise ValueError(f"actions must have shape ({n}, {2 * k}){hint}, got {a.shape}")
        a = a.astype(float)
        used = np.ones(n, dtype=bool)
        used[ignored] = False
        for i in np.flatnonzero(used & ~np.all(np.isfinite(a), axis=1)):
            check_array(f"action of env {int(i)}", a[i], (2 * k,))
        a[~used] = 0.0
        return a.reshape(n, k, 2)

    def _seeds(self, seed) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        elif isinstance(seed, (list, tuple, np.ndarray)):
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed: a list of seeds must have num_envs={n} entries, got {len(seeds)}")
        else:
            raise ValueError(f"seed must be an integer >= 0, a list of num_envs={n} of them (or None), got {seed!r}")
        return [check_seed(f"seed of env {i}", s) for i, s in enumerate(seeds)]

    def _reset_options(self, options) -> tuple[list[int], list[dict | None]]:
        """(envs to reset, their options) from ``reset``'s ``options``."""
        n = self.num_envs
        if options is None or isinstance(options, dict):
            opts = dict(options or {})
            mask = opts.pop("reset_mask", None)
            if mask is None:
                return list(range(n)), [opts or None] * n
            mask = np.asarray(mask)
            if mask.dtype != np.bool_ or mask.shape != (n,) or not mask.any():
                raise ValueError(f"options['reset_mask'] must be an ({n},) bool array with a True, got {mask!r}")
            envs = [int(i) for i in np.flatnonzero(mask)]
            return envs, [opts or None] * len(envs)
        if not isinstance(options, (list, tuple)):
            raise ValueError(f"options must be a dict or a list of num_envs={n} dicts (or None), got {options!r}")
        per_env = list(options)
        if len(per_env) != n or not all(o is None or isinstance(o, dict) for o in per_env):
            raise ValueError(f"options must be a dict or a list of num_envs={n} dicts (or None), got {options!r}")
        if any(o is not None and "reset_mask" in o for o in per_env):
            raise ValueError("options: 'reset_mask' goes in one options dict for the batch, not in a per-env entry")
        return list(range(n)), per_env

    def _hook(self, i: int, seed: int | None, options: dict | None) -> dict | None:
        return options if self.options_hook is None else self.options_hook(i, seed, options)

    # ------------------------------------------------------------------ views
    def observation_table(self) -> str:
        """A markdown table of one env's observation, with exact indices (as ``SLASS-v0``'s)."""
        return self.core.obs_builder.table(self.core.obs_builder.global_blocks)

    def agent_observations(self) -> np.ndarray:
        """(N, K, D_agent) the per-robot observations of the current state (the PettingZoo env's)."""
        return self.core.agent_observations()

    def belief(self, i: int) -> Belief:
        """Env ``i``'s belief as a read-only single-env view (:class:`slass_env.RBPF`, ...): its
        arrays are read-only, setting its weights or filtering raises ``RuntimeError``, its
        ``rng`` and ``health`` are copies, so nothing done to it changes env ``i``."""
        if self.config.decentralised:  # the team's view and each robot's own filter
            return DecentralisedBelief(self.core.belief, int(i))  # type: ignore[return-value]  # no source_hypotheses
        return belief_view(self.config.belief, self.core.belief, int(i), readonly=True)

    true_robot_positions = truth_view("robot_positions", "Ground truth (N, K, 2), a read-only copy (evaluation only).")
    true_source_position = truth_view("source_position", "Ground truth (N, 2), a read-only copy.")
    stopped = truth_view("stopped", "(N, K) robots that have stopped (by the stop rule), a read-only copy.")
