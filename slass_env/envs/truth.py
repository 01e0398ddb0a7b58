"""Read-only copies of the world's ground truth, for evaluation (never for observations)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["truth_view"]


def truth_view(attribute: str, doc: str) -> property:
    """A property returning a read-only copy of ``self.core.world.<attribute>``, documented by ``doc``."""

    def get(self: Any) -> np.ndarray:
        copy = np.array(getattr(self.core.world, attribute), copy=True)
        copy.flags.writeable = False
        return copy

    return property(get, doc=doc)
