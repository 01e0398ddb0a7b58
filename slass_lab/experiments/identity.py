"""What a trial *is*: a content hash of everything that decides its result.

A trial file's name ends in :func:`digest` of the trial's identity (the policy spec as
written, the policy's name, options and :meth:`describe`, the content hash of a learned
agent's model file, the full :class:`SLASSConfig`, the seed and the cycle count), so two
trials that could differ never share a file and a replaced model never reuses old trials.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

#: Bumped when the identity's layout changes (old trial files then stop matching).
IDENTITY_VERSION = 1

#: :class:`SLASSConfig` fields added since version 1, with their defaults: a config holding
#: the default leaves the field out of the identity (it cannot change the result), so the
#: trials recorded before the field existed keep their names.
LATER_CONFIG_DEFAULTS: dict[str, Any] = {
    "reward_estimate": 0.0,
    "separation": "paper",
    "separation_risk": 0.01,
    "separation_margin": 0.5,
}


def config_identity(config: dict) -> dict:
    """A config's :meth:`~slass_env.SLASSConfig.to_dict` as it enters an identity (without
    the fields of :data:`LATER_CONFIG_DEFAULTS` at their defaults)."""
    return {k: v for k, v in config.items() if not (k in LATER_CONFIG_DEFAULTS and v == LATER_CONFIG_DEFAULTS[k])}


def canonical(obj: Any) -> str:
    """``obj`` as canonical JSON (sorted keys, no spaces): equal values, equal text."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def digest(obj: Any, length: int = 16) -> str:
    """The first ``length`` hex digits of the SHA-256 of :func:`canonical` ``(obj)``."""
    return hashlib.sha256(canonical(obj).encode()).hexdigest()[:length]


def model_files(model: str) -> list[Path]:
    """The files that the sb3 option ``model`` (a path or a shipped model's name) loads:
    the weights (or a trusted legacy zip) and, when present, the JSON of the same name
    beside it (the only metadata the loader reads)."""
    from policies.learned.names import resolve_model_path

    path = resolve_model_path(model)
    meta = path.with_suffix(".json")
    return [path, meta] if meta.is_file() else [path]


def model_fingerprint(model: str) -> str:
    """SHA-256 of the bytes of the file(s) ``model`` names (``FileNotFoundError`` /
    ``OSError`` when they cannot be read). The one place that knows a model's files."""
    h = hashlib.sha256()
    for i, path in enumerate(model_files(model)):
        h.update(b"\0file %d\0" % i)
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()
