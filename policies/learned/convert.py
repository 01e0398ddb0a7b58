"""A trusted legacy SB3 ``.zip`` converted to the safe agent format (:mod:`policies.learned.format`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .format import load_zip, read_metadata, save_agent
from .policy import SB3Policy
from .reference import NumpyMLP, sample_observations


def convert_zip(zip_path: str | Path, out: str | Path | None = None, route: str | None = None) -> Path:
    """Convert a *trusted* SB3 ``.zip`` (it is unpickled) to the safe format: ``out`` (default:
    the zip's path with ``.pt``) and its JSON, keeping the metadata of the JSON beside the
    zip. Checks that the converted agent gives identical actions; returns ``out``."""
    zip_path = Path(zip_path)
    model = load_zip(zip_path)
    meta = read_metadata(zip_path)
    out = save_agent(model, out or zip_path.with_suffix(".pt"), meta, route or meta.get("route"))
    converted = SB3Policy(model=out)
    obs = sample_observations(model.observation_space, 256)
    before, after = model.predict(obs, deterministic=True)[0], converted.model.predict(obs, deterministic=True)[0]
    fast = NumpyMLP.from_policy(model.policy)
    same_fast = fast is None or (converted._forward is not None and np.array_equal(fast(obs), converted._forward(obs)))
    if not (np.array_equal(before, after) and same_fast):
        raise ValueError(f"converted agent {out} does not give the actions of {zip_path}")
    return out
