"""The safe file format of a Stable-Baselines3 agent, and the legacy ``.zip`` loader.

Model files are code unless they are data. An SB3 ``.zip`` unpickles Python objects when
loaded, so a crafted one runs arbitrary code: :func:`load_zip` is only called with the
caller's explicit trust. The safe format (written by ``slass train``, :func:`save_agent`
and :func:`policies.learned.convert.convert_zip`) is a pair of files:

- ``NAME.pt``: the SB3 policy network's ``state_dict`` (tensors only), read with
  ``torch.load(weights_only=True)``, which refuses anything but tensors and plain containers;
- ``NAME.json``: the training metadata, with an ``"agent"`` section holding everything
  needed to rebuild the network (algorithm, route, observation/action space shapes and
  bounds, net_arch, activation, features extractor by name, SB3 and torch versions) and
  the sha256 of ``NAME.pt``. A JSON is matched to its weights by file name and by that
  hash; no other JSON (a run directory's ``metadata.json``, say) is ever read.

The network is rebuilt from a whitelist: the SB3 policy class of the algorithm (PPO / A2C:
``ActorCriticPolicy``, SAC: ``SACPolicy``), activations ``tanh`` / ``relu``, features
extractors ``flatten`` / ``magnified`` (:class:`MagnifiedObs`), and scalar options only.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

#: The ``"format"`` of a safe agent's JSON ``"agent"`` section.
AGENT_FORMAT = "slass-sb3-agent/1"
#: Scalar constructor arguments of the SB3 policies that a safe agent's JSON may set, and their types.
POLICY_KWARGS: dict[str, type | tuple[type, ...]] = {
    "normalize_images": bool,
    "use_sde": bool,
    "log_std_init": (int, float),
    "squash_output": bool,
    "full_std": bool,
    "use_expln": bool,
    "ortho_init": bool,
    "clip_mean": (int, float),
    "n_critics": int,
    "share_features_extractor": bool,
}

#: Bounds a safe agent's JSON is held to before anything is allocated: a crafted JSON with
#: a valid hash must not exhaust memory (a layer of 2**40 units, 10**12 critics).
MAX_LAYER_WIDTH = 4096
MAX_LAYERS = 16
MAX_CRITICS = 10
#: The most parameters a safe agent's network may have (about 80 MB of float32), counted from
#: its JSON before the network is built (layers, critics and target critics included).
MAX_PARAMETERS = 20_000_000

UNTRUSTED_ZIP = (
    "SB3 model {path} is a Stable-Baselines3 .zip: loading it unpickles Python objects, so a crafted "
    "file runs arbitrary code. Load only a file you trust, with trust=True "
    "(policies.make('sb3', model=..., trust=True)), or convert it once with "
    "policies.learned.convert.convert_zip(path) to the safe .pt + .json format written by `slass train`"
)


def read_metadata(model_path: Path) -> dict:
    """The metadata JSON of ``model_path``: ``<stem>.json`` beside it and no other; ``{}`` if
    there is none; ``ValueError`` if corrupt. (Whether it belongs to the model is checked by
    the weights hash, :func:`load_agent`.)"""
    meta_path = Path(model_path).with_suffix(".json")
    if not meta_path.is_file():
        return {}
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"SB3 model metadata {meta_path} is not valid JSON: {e}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"SB3 model metadata {meta_path} must be a JSON object")
    return meta


def _magnified_obs() -> type:
    """:class:`MagnifiedObs` (built on first use, so that importing this module loads no torch)."""
    global _MAGNIFIED
    if _MAGNIFIED is None:
        import torch as th
        from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

        class MagnifiedObs(BaseFeaturesExtractor):
            """Features ``concat(x, x / (|x| + eps))`` of a flat Box observation ``x`` (see
            :mod:`train.features`)."""

            def __init__(self, observation_space, eps: float = 0.02) -> None:
                n = int(np.prod(observation_space.shape))
                super().__init__(observation_space, features_dim=2 * n)
                if not eps > 0:
                    raise ValueError(f"eps must be > 0, got {eps!r}")
                self.eps = float(eps)

            def forward(self, observations: th.Tensor) -> th.Tensor:
                x = th.flatten(observations, start_dim=1)
                return th.cat([x, x / (x.abs() + self.eps)], dim=1)

            def numpy_forward(self, x: np.ndarray) -> np.ndarray:
                """The same map in NumPy (used by :class:`policies.learned.policy.SB3Policy`'s fast path)."""
                x = np.asarray(x, dtype=np.float32).reshape(len(x), -1)
                return np.concatenate([x, x / (np.abs(x) + np.float32(self.eps))], axis=1)

        MagnifiedObs.__module__, MagnifiedObs.__qualname__ = __name__, "MagnifiedObs"  # pickled by reference
        _MAGNIFIED = MagnifiedObs
    return _MAGNIFIED


_MAGNIFIED: type | None = None


def __getattr__(name: str) -> Any:
    if name == "MagnifiedObs":
        return _magnified_obs()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _sb3_tables() -> tuple[dict, dict, dict]:
    """(policy class per algorithm, activation per name, features extractor per name)."""
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor
    from stable_baselines3.sac.policies import SACPolicy
    from torch import nn

    policies = {"PPO": ActorCriticPolicy, "A2C": ActorCriticPolicy, "SAC": SACPolicy}
    return policies, {"tanh": nn.Tanh, "relu": nn.ReLU}, {"flatten": FlattenExtractor, "magnified": _magnified_obs()}


def _box_to_json(space: Any) -> dict:
    from gymnasium import spaces

    if not isinstance(space, spaces.Box):
        raise ValueError(f"the safe agent format takes Box spaces only, got {space}")

    def values(a):  # inf and nan as strings: the JSON stays standard
        return [v if math.isfinite(v) else str(v) for v in np.asarray(a, dtype=float).ravel().tolist()]

    return {"shape": list(space.shape), "dtype": str(space.dtype), "low": values(space.low), "high": values(space.high)}


def _box_from_json(spec: Any) -> Any:
    from gymnasium import spaces

    shape = spec["shape"]
    if not isinstance(shape, list) or not all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in shape):
        raise ValueError(f"space shape must be a list of positive integers, got {shape!r}")
    shape = tuple(shape)
    if spec["dtype"] not in ("float32", "float64"):
        raise ValueError(f"space dtype must be float32 or float64, got {spec['dtype']!r}")
    low, high = (np.array([float(v) for v in spec[k]], dtype=spec["dtype"]).reshape(shape) for k in ("low", "high"))
    return spaces.Box(low, high, shape, dtype=spec["dtype"])


def agent_spec(model: Any, route: str | None = None) -> dict:
    """The JSON description that rebuilds ``model``'s policy network (``ValueError`` if the
    safe format cannot describe it: another algorithm, activation or features extractor)."""
    import stable_baselines3
    import torch

    classes, activations, extractors = _sb3_tables()
    algorithm, policy = type(model).__name__, model.policy
    params = policy._get_constructor_parameters()
    act = {v: k for k, v in activations.items()}.get(params["activation_fn"])
    ext = {v: k for k, v in extractors.items()}.get(params["features_extractor_class"])
    ext_kwargs = dict(params.get("features_extractor_kwargs") or {})
    if algorithm not in classes or not isinstance(policy, classes[algorithm]):
        raise ValueError(f"the safe agent format takes {sorted(classes)} with their MlpPolicy, got {algorithm}")
    if act is None or ext is None or not all(isinstance(v, (int, float)) for v in ext_kwargs.values()):
        raise ValueError(
            f"the safe agent format cannot describe activation {params['activation_fn']} / features "
            f"extractor {params['features_extractor_class']}({ext_kwargs})"
        )
    kwargs = {k: params[k] for k in POLICY_KWARGS if params.get(k) is not None}
    kwargs["share_features_extractor"] = bool(policy.share_features_extractor)
    return {
        "format": AGENT_FORMAT,
        "algorithm": algorithm,
        "route": route,
        "observation_space": _box_to_json(policy.observation_space),
        "action_space": _box_to_json(policy.action_space),
        "net_arch": params["net_arch"],
        "activation": act,
        "features_extractor": ext,
        "features_extractor_kwargs": ext_kwargs,
        "policy_kwargs": kwargs,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
    }


def save_agent(
    model: Any, path: str | Path, metadata: dict | None = None, route: str | None = None, state_dict: dict | None = None
) -> Path:
    """Write ``model``'s policy in the safe format: ``path`` (``.pt``, the weights; those of
    ``state_dict`` if given, e.g. an earlier best) and ``path`` with ``.json`` (``metadata``
    plus the ``"agent"`` section, with the weights' sha256). Returns ``path``."""
    import torch

    path = Path(path)
    if path.suffix != ".pt":
        raise ValueError(f"a safe agent's weights file ends in .pt, got {path}")
    spec = agent_spec(model, route)
    state = model.policy.state_dict() if state_dict is None else state_dict
    buf = io.BytesIO()
    torch.save({k: v.detach().cpu().clone() for k, v in state.items()}, buf)
    spec["weights_sha256"] = hashlib.sha256(buf.getvalue()).hexdigest()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(buf.getvalue())
    path.with_suffix(".json").write_text(json.dumps({**(metadata or {}), "agent": spec}, indent=2) + "\n")
    return path


def load_agent(path: str | Path) -> tuple[Any, dict]:
    """``(SB3 policy, metadata)`` of a safe agent: the JSON must be ``<stem>.json`` and record
    the weights' sha256; the network is rebuilt from it and only the tensors are loaded.
    ``ValueError`` naming the file for a missing, mismatched or malformed part."""
    import torch

    path = Path(path)
    meta_path = path.with_suffix(".json")
    meta = read_metadata(path)
    spec = meta.get("agent")
    if not isinstance(spec, dict) or spec.get("format") != AGENT_FORMAT:
        raise ValueError(
            f"SB3 agent {path} needs its metadata {meta_path} with an 'agent' section of format "
            f"{AGENT_FORMAT!r} (written by `slass train` or convert_zip) to rebuild the network"
        )
    data = path.read_bytes()
    digest = hashlib.sha256(data).hexdigest()
    if digest != spec.get("weights_sha256"):
        raise ValueError(
            f"SB3 agent {path} (sha256 {digest}) does not match its metadata {meta_path} (sha256 "
            f"{spec.get('weights_sha256')}): the JSON belongs to another model or the file changed"
        )
    classes, activations, extractors = _sb3_tables()
    try:
        kwargs = dict(spec["policy_kwargs"])
        for k, v in kwargs.items():
            if k not in POLICY_KWARGS or not isinstance(v, POLICY_KWARGS[k]):
                raise ValueError(f"policy_kwargs {k!r}: {v!r}")
        critics = kwargs.get("n_critics", 2)
        if isinstance(critics, bool) or not 1 <= critics <= MAX_CRITICS:
            raise ValueError(f"policy_kwargs 'n_critics' must be 1 to {MAX_CRITICS}, got {critics!r}")
        if kwargs.get("squash_output") and not kwargs.get("use_sde"):
            raise ValueError("policy_kwargs 'squash_output' needs 'use_sde' (SB3 squashes only gSDE actions)")
        action_space = _box_from_json(spec["action_space"])
        if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
            raise ValueError("action_space bounds must be finite")
        count = _parameter_count(spec["algorithm"], spec["observation_space"], action_space, spec["net_arch"], critics)
        if count > MAX_PARAMETERS:
            raise ValueError(f"net_arch: the network would have {count:,} parameters, at most {MAX_PARAMETERS:,}")
        policy = classes[spec["algorithm"]](
            _box_from_json(spec["observation_space"]),
            _box_from_json(spec["action_space"]),
            lambda _: 0.0,
            net_arch=_net_arch(spec["net_arch"]),
            activation_fn=activations[spec["activation"]],
            features_extractor_class=extractors[spec["features_extractor"]],
            features_extractor_kwargs={k: float(v) for k, v in dict(spec["features_extractor_kwargs"]).items()},
            **kwargs,
        )
    except (KeyError, TypeError, ValueError, AssertionError, RuntimeError) as e:  # SB3 asserts some options
        raise ValueError(
            f"SB3 agent metadata {meta_path} does not describe a network: {type(e).__name__}: {e}"
        ) from None
    try:
        state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
        if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
            raise TypeError("not a state_dict of tensors")
        policy.load_state_dict(state, strict=True)
    except Exception as e:  # weights_only refuses code and objects; a wrong shape or a missing key
        raise ValueError(
            f"SB3 agent weights {path} do not load into the network of {meta_path}: {type(e).__name__}: {e}"
        ) from None
    policy.set_training_mode(False)
    return policy, meta


def _parameter_count(algorithm: str, obs_spec: Any, action_space: Any, arch: Any, critics: int) -> int:
    """The parameters of the network a JSON describes (an upper estimate: flattened features)."""
    layers = _net_arch(arch)
    obs = int(np.prod(obs_spec["shape"])) if isinstance(obs_spec, dict) else 0
    act = int(np.prod(action_space.shape))
    pi = layers.get("pi", []) if isinstance(layers, dict) else layers
    vf = layers.get("vf", layers.get("qf", [])) if isinstance(layers, dict) else layers

    def mlp(n_in: int, sizes: list, n_out: int) -> int:
        total, prev = 0, n_in
        for n in [*sizes, n_out]:
            total += prev * n + n
            prev = n
        return total

    if algorithm == "SAC":
        return mlp(obs, pi, 2 * act) + 2 * critics * mlp(obs + act, vf, 1)
    return mlp(obs, pi, act) + mlp(obs, vf, 1) + act


def _net_arch(arch: Any) -> list[int] | dict[str, list[int]]:
    def sizes(v: Any) -> list[int]:
        if not isinstance(v, list) or not all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in v):
            raise ValueError(f"net_arch sizes must be a list of positive integers, got {v!r}")
        if len(v) > MAX_LAYERS or any(n > MAX_LAYER_WIDTH for n in v):
            raise ValueError(f"net_arch: at most {MAX_LAYERS} layers of at most {MAX_LAYER_WIDTH} units, got {v!r}")
        return v

    if isinstance(arch, dict):
        return {str(k): sizes(v) for k, v in arch.items()}
    return sizes(arch)


# ---------------------------------------------------------------------- legacy .zip (trusted only)
def _sniff_algorithm(zip_path: Path) -> str:
    """The SB3 algorithm of a saved zip, from the policy class's module in its ``data`` entry."""
    try:
        with zipfile.ZipFile(zip_path) as zf:
            data = json.loads(zf.read("data"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
        raise ValueError(f"SB3 model {zip_path} is not a readable Stable-Baselines3 zip: {e}") from None
    module = str(data.get("policy_class", {}).get("__module__", ""))
    for algo in ("sac", "td3", "ddpg", "a2c"):
        if f".{algo}." in module:
            return algo.upper()
    return "PPO"


def load_zip(path: Path, algorithm: str | None = None) -> Any:
    """The SB3 model of a trusted zip (this unpickles it: call only with the caller's trust)."""
    import stable_baselines3 as sb3

    classes: dict[str, Any] = {"PPO": sb3.PPO, "SAC": sb3.SAC, "A2C": sb3.A2C, "TD3": sb3.TD3, "DDPG": sb3.DDPG}
    key = str(algorithm or _sniff_algorithm(path)).upper()
    if key not in classes:
        raise ValueError(f"unknown SB3 algorithm {algorithm!r}; known: {sorted(classes)}")
    try:
        return classes[key].load(str(path), device="cpu")
    except Exception as e:  # corrupt zip, wrong algorithm, truncated file, ...
        raise ValueError(f"could not load SB3 {key} model {path}: {type(e).__name__}: {e}") from None
