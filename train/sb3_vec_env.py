"""Stable-Baselines3 ``VecEnv``s over the batched SLASS vector env (one process, no Python
loop over the envs): :func:`sb3_vec_env` for the centralised agents (``PPO``/``SAC`` on
``SLASS-v0``), :func:`sb3_agents_vec_env` for the shared-parameter route (every robot of
every env one agent-env, N * K in all, as SuperSuit's concatenated Markov vector env).

    venv = sb3_vec_env(64, config, options_hook=mixed_source_hook(64, 0.25))
    venv.seed(train_env_seed(seed, 0))          # env i: train_env_seed(seed, 0) + i
    model = PPO("MlpPolicy", VecMonitor(venv), seed=seed)

SB3's conventions: autoreset in the same step (the returned observation of an ended env is
its next episode's first; the final one is ``info["terminal_observation"]``),
``info["TimeLimit.truncated"]`` for a time limit, ``is_success`` in the info of an
episode's last step, per-env ``seed()`` / ``set_options()`` applied at the next
``reset()``. Stable-Baselines3 is imported when a VecEnv is made, not with this module.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from slass_env.envs.vector_env import SLASSVectorEnv
from slass_env.model.config import SLASSConfig

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv

    from slass_env.envs.vector_env import OptionsHook


def sb3_vec_env(
    num_envs: int, config: SLASSConfig | None = None, *, options_hook: OptionsHook | None = None, **config_fields: Any
) -> VecEnv:
    """An SB3 ``VecEnv`` of ``num_envs`` centralised ``SLASS-v0`` envs, batched.

    Spaces: ``SLASS-v0``'s single observation and action spaces. ``options_hook(i, seed,
    options) -> options`` rewrites env i's reset options at every reset (see
    :class:`~slass_env.envs.vector_env.SLASSVectorEnv`; :func:`mixed_source_hook`).
    """
    venv = SLASSVectorEnv(num_envs, config, autoreset_mode="SameStep", options_hook=options_hook, **config_fields)
    return _classes()[0](venv)


def sb3_agents_vec_env(
    num_envs: int,
    config: SLASSConfig | None = None,
    *,
    reward_sharing: str = "team",
    options_hook: OptionsHook | None = None,
    **config_fields: Any,
) -> VecEnv:
    """An SB3 ``VecEnv`` of the ``num_envs * K`` robots of ``num_envs`` batched envs.

    Agent-env ``n * K + k`` is robot k of env n (SuperSuit's order): the PettingZoo env's
    per-robot observation and ``Box(-1, 1, (2,))`` action, the team reward or, with
    ``reward_sharing="individual"``, the robot's own; the K agent-envs of an env end
    together. ``seed(s)`` seeds env n with ``s + n`` (as the training scripts seed their
    PettingZoo envs); options of env n are those of agent-env ``n * K``.
    """
    if reward_sharing not in ("team", "individual"):
        raise ValueError(f"reward_sharing must be 'team' or 'individual', got {reward_sharing!r}")
    venv = SLASSVectorEnv(num_envs, config, autoreset_mode="SameStep", options_hook=options_hook, **config_fields)
    venv.record_final_agent_observations = True
    return _classes()[1](venv, reward_sharing)


def mixed_teams_vec_env(venvs: list[VecEnv]) -> VecEnv:
    """One SB3 ``VecEnv`` of several :func:`sb3_agents_vec_env`, one per team size K: the
    agent-envs of the first, then of the second, ... (a shared-parameter agent trained on
    every K at once; its per-robot observation must be of one size for all, as
    ``agent_observation="neighbours"`` is). ``seed(s)`` gives the batched envs of all of
    them consecutive seeds s, s + 1, ... (no two share a stream).

    Raises:
        ValueError: if the vector envs' observation or action spaces differ.
    """
    return _classes()[2](list(venvs))


def central_venv(args: Any, config: SLASSConfig) -> Any:
    """An SB3 VecEnv of ``args.num_envs`` centralised envs: the batched vector env
    (``args.vec_env == "batched"``, the default) or a DummyVecEnv of single envs. Both give
    the same episodes for the same seeds (tested)."""
    hook_or_none = None
    if args.vec_env == "batched":
        if args.randomize_source:
            hook_or_none = mixed_source_hook(args.num_envs, args.paper_source_fraction)
        return sb3_vec_env(args.num_envs, config, options_hook=hook_or_none)
    from stable_baselines3.common.vec_env import DummyVecEnv

    from train.envs import make_gym_env

    return DummyVecEnv([lambda: make_gym_env(args, config) for _ in range(args.num_envs)])


def mixed_source_hook(num_envs: int, paper_fraction: float) -> Callable:
    """The training scripts' random sources for a batched env: env i's own
    :class:`~train.envs.MixedSourceChooser` (the paper's source with probability
    ``paper_fraction``, else ``"random"``), seeded from env i's reset seed."""
    from train.envs import MixedSourceChooser

    choosers = [MixedSourceChooser(paper_fraction) for _ in range(num_envs)]
    return functools.partial(_choose, choosers)


def _choose(choosers, i: int, seed: int | None, options: dict | None) -> dict:
    return choosers[i].options(seed, options)


def env_infos(vinfo: dict, n: int) -> list[dict]:
    """Gymnasium's vector info (arrays with ``_key`` masks) as one dict per env."""
    out: list[dict] = [{} for _ in range(n)]
    for key, value in vinfo.items():
        if key.startswith("_") or key in ("final_obs", "final_info"):
            continue
        mask = vinfo.get("_" + key, np.ones(n, dtype=bool))
        rows = env_infos(value, n) if isinstance(value, dict) else None
        for i in np.flatnonzero(mask):
            if rows is not None:
                out[i][key] = rows[i]
            else:
                v = value[i]
                out[i][key] = v.item() if isinstance(v, np.generic) else (v.copy() if isinstance(v, np.ndarray) else v)
    return out


@functools.cache
def _classes():
    """The two VecEnv classes, made on first use (so that SB3 is imported only then)."""
    from stable_baselines3.common.vec_env import VecEnv

    class _Base(VecEnv):
        def __init__(self, venv: SLASSVectorEnv, num_envs: int, observation_space, action_space):
            self.venv = venv
            self.render_mode = None
            super().__init__(num_envs, observation_space, action_space)
            self._actions: np.ndarray | None = None

        def _reset_batched(self, per: int) -> None:
            n = self.venv.num_envs
            seeds = [self._seeds[i * per] for i in range(n)]
            options = [self._options[i * per] or None for i in range(n)]
            _, vinfo = self.venv.reset(seed=seeds, options=options)
            infos = env_infos(vinfo, n)
            self.reset_infos = [infos[i // per] for i in range(self.num_envs)]
            self._reset_seeds()
            self._reset_options()

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = np.asarray(actions)

        def close(self) -> None:
            self.venv.close()

        def get_attr(self, attr_name: str, indices=None) -> list:
            """The vector env's attribute, once per (agent-)env asked for (they share it)."""
            return [getattr(self.venv, attr_name)] * len(self._indices(indices))

        def set_attr(self, attr_name: str, value, indices=None) -> None:
            setattr(self.venv, attr_name, value)

        def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
            """Calls the vector env's method once; its result stands for every (agent-)env asked for."""
            result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
            return [result] * len(self._indices(indices))

        def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
            return [False] * len(self._indices(indices))

        def get_images(self) -> list:
            return [None] * self.num_envs

        def _indices(self, indices) -> list[int]:
            if indices is None:
                return list(range(self.num_envs))
            return [indices] if isinstance(indices, int) else list(indices)

    class SLASSSB3VecEnv(_Base):
        """The batched ``SLASS-v0`` as an SB3 VecEnv (see :func:`sb3_vec_env`)."""

        def __init__(self, venv: SLASSVectorEnv):
            super().__init__(venv, venv.num_envs, venv.single_observation_space, venv.single_action_space)

        def reset(self) -> np.ndarray:
            self._reset_batched(1)
            return self.venv.core.centralised_observations()

        def step_wait(self):
            obs, reward, terminated, truncated, vinfo = self.venv.step(cast(np.ndarray, self._actions))
            done = terminated | truncated
            infos = env_infos(vinfo, self.num_envs)
            if done.any():
                final = env_infos(vinfo["final_info"], self.num_envs)
                for i in np.flatnonzero(done).tolist():
                    infos[i] = {**final[i], "terminal_observation": vinfo["final_obs"][i]}
            for i in range(self.num_envs):
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            return obs, reward.astype(np.float32), done, infos

    class SLASSAgentsSB3VecEnv(_Base):
        """The robots of the batched env as N * K SB3 agent-envs (see :func:`sb3_agents_vec_env`)."""

        def __init__(self, venv: SLASSVectorEnv, reward_sharing: str):
            from gymnasium import spaces

            low, high = venv.core.obs_builder.agent_bounds
            self.k = venv.config.num_robots
            self.reward_sharing = reward_sharing
            obs_space = spaces.Box(low, high, dtype=np.float32)
            act_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
            super().__init__(venv, venv.num_envs * self.k, obs_space, act_space)

        def seed(self, seed: int | None = None) -> list[int | None]:
            """Env n (its K agent-envs) is seeded ``seed + n`` at the next reset."""
            super().seed(seed)
            base = cast(int, self._seeds[0])  # super().seed(None) draws one
            self._seeds = [base + i // self.k for i in range(self.num_envs)]
            return self._seeds

        def reset(self) -> np.ndarray:
            self._reset_batched(self.k)
            return self.venv.agent_observations().reshape(self.num_envs, -1)

        def step_wait(self):
            n, k = self.venv.num_envs, self.k
            _, team, terminated, truncated, vinfo = self.venv.step(cast(np.ndarray, self._actions).reshape(n, 2 * k))
            done = terminated | truncated
            obs = self.venv.agent_observations().reshape(n * k, -1)
            if self.reward_sharing == "team":
                rewards = np.repeat(team, k)
            else:
                rewards = self.venv.last_robot_rewards.reshape(-1)
            infos = env_infos(vinfo, n)
            final = env_infos(vinfo["final_info"], n) if done.any() else None
            final_obs = self.venv.final_agent_observations
            agent_infos = []
            for i in range(n * k):
                e, r = divmod(i, k)
                info = dict(cast(list, final)[e] if done[e] else infos[e])  # final: when an env is done
                info["distance"] = float(info["distances"][r])
                info["TimeLimit.truncated"] = bool(truncated[e] and not terminated[e])
                if done[e]:
                    info["terminal_observation"] = cast(np.ndarray, final_obs)[e, r].copy()
                agent_infos.append(info)
            return obs, rewards.astype(np.float32), np.repeat(done, k), agent_infos

    class MixedTeamsVecEnv(VecEnv):
        """Agent-env vector envs of several team sizes as one (see :func:`mixed_teams_vec_env`)."""

        def __init__(self, venvs: list) -> None:
            if not venvs:
                raise ValueError("mixed_teams_vec_env needs at least one vector env")
            first = venvs[0]
            for v in venvs[1:]:
                same_obs = (
                    v.observation_space.shape == first.observation_space.shape
                    and np.array_equal(v.observation_space.low, first.observation_space.low)
                    and np.array_equal(v.observation_space.high, first.observation_space.high)
                )
                if not same_obs or v.action_space != first.action_space:
                    raise ValueError(
                        "mixed_teams_vec_env: every team's per-robot observation and action spaces must be the same "
                        f"(agent_observation='neighbours'), got {v.observation_space} and {first.observation_space}"
                    )
            self.venvs = venvs
            self.counts = [v.num_envs for v in venvs]
            self.edges = np.cumsum([0, *self.counts])
            self.render_mode = None
            super().__init__(int(self.edges[-1]), first.observation_space, first.action_space)

        def _parts(self, values) -> list:
            return [values[a:b] for a, b in zip(self.edges[:-1], self.edges[1:], strict=True)]

        def seed(self, seed: int | None = None) -> list:
            if seed is None:
                return [v.seed(None) for v in self.venvs]
            out, base = [], int(seed)
            for v in self.venvs:
                out += v.seed(base)
                base += v.venv.num_envs  # the next team's batched envs go on from here
            return out

        def set_options(self, options=None) -> None:
            parts = self._parts(options) if isinstance(options, list) else [options] * len(self.venvs)
            for v, o in zip(self.venvs, parts, strict=True):
                v.set_options(o)

        def reset(self) -> np.ndarray:
            obs = [v.reset() for v in self.venvs]
            self.reset_infos = [i for v in self.venvs for i in v.reset_infos]
            return np.concatenate(obs)

        def step_async(self, actions: np.ndarray) -> None:
            for v, a in zip(self.venvs, self._parts(np.asarray(actions)), strict=True):
                v.step_async(a)

        def step_wait(self):
            results = [v.step_wait() for v in self.venvs]
            obs, rewards, dones, infos = zip(*results, strict=True)
            return np.concatenate(obs), np.concatenate(rewards), np.concatenate(dones), [i for x in infos for i in x]

        def close(self) -> None:
            for v in self.venvs:
                v.close()

        def _each(self, indices) -> list[tuple[int, int]]:
            idx = range(self.num_envs) if indices is None else ([indices] if isinstance(indices, int) else indices)
            return [(int(np.searchsorted(self.edges, i, side="right") - 1), int(i)) for i in idx]

        def get_attr(self, attr_name: str, indices=None) -> list:
            return [self.venvs[j].get_attr(attr_name, [i - self.edges[j]])[0] for j, i in self._each(indices)]

        def set_attr(self, attr_name: str, value, indices=None) -> None:
            for v in self.venvs:
                v.set_attr(attr_name, value)

        def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list:
            return [
                self.venvs[j].env_method(method_name, *method_args, indices=[i - self.edges[j]], **method_kwargs)[0]
                for j, i in self._each(indices)
            ]

        def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
            return [False] * len(self._each(indices))

        def get_images(self) -> list:
            return [None] * self.num_envs

    return SLASSSB3VecEnv, SLASSAgentsSB3VecEnv, MixedTeamsVecEnv
