"""The vector env's info: the batched core's arrays in Gymnasium's vector-info convention."""

from __future__ import annotations

import numpy as np

#: The info keys of ``SLASS-v0`` that are Python scalars, with the dtype Gymnasium's
#: ``VectorEnv._add_info`` gives them when it batches single envs' infos.
SCALAR_DTYPES = {
    "cycle": np.int64,
    "source_error": np.float64,
    "min_separation": np.float64,
    "separation_violations": np.int64,
    "separation_violations_total": np.int64,
    "success": np.bool_,
    "is_success": np.bool_,
}


def _masked(value: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``value`` where ``mask`` (the env axis), the dtype's zero elsewhere."""
    out = np.zeros_like(value)
    out[mask] = value[mask]
    return out


def _add(out: dict, key: str, value: np.ndarray, mask: np.ndarray, full: bool) -> None:
    out[key] = value if full else _masked(value, mask)
    out["_" + key] = mask.copy()


def vector_info(infos: dict, mask: np.ndarray) -> dict:
    """Gymnasium's vector info of the envs in ``mask`` from :meth:`BatchedCore.infos`.

    Each key is a fixed-shape array with a leading env axis (zeros outside ``mask``) and a
    boolean mask ``_key``, exactly as ``SyncVectorEnv`` batches the single envs' infos.
    """
    out: dict = {}
    full = bool(mask.all())
    for key, value in infos.items():
        if key == "done":
            continue
        _add(out, key, np.asarray(value, dtype=SCALAR_DTYPES.get(key)), mask, full)
    return out
