"""The shipped agents and the one recommended for each team size.

Agents ship as files of the safe format (:mod:`policies.learned.format`) in :data:`MODELS_DIR`;
``models/recommended.json`` names the agent :func:`policies.make` loads as ``"learned"`` for
each K, with its :class:`policies.learned.policy.SB3Policy` options. A bare name (``"ppo_campaign_K3"``)
is a shipped agent; anything with a ``/``, a leading ``.`` or ``~`` is a path.
"""

from __future__ import annotations

import json
from pathlib import Path

#: Where the shipped agents live.
MODELS_DIR = Path(__file__).resolve().parent / "models"


def shipped_models() -> list[str]:
    """Names of the models shipped in :data:`MODELS_DIR` (``"mi_imitation_K2"``, ...)."""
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
