"""Who hears whom: the message links of decentralised SLASS (beyond the paper).

Each cycle every robot broadcasts one message (:mod:`slass_env.belief.decentralised`);
robot k hears robot j's when their true distance is at most ``communication_radius``
(``None``: always) and the message is not lost, independently with probability
``message_dropout``. A robot always "hears" itself.
"""

from __future__ import annotations

import numpy as np


def heard_links(
    positions: np.ndarray,
    communication_radius: float | None,
    message_dropout: float,
    uniforms: np.ndarray | None = None,
) -> np.ndarray:
    """``heard (N, K, K)``: ``heard[n, k, j]`` robot k of env n receives robot j's message.

    ``positions (N, K, 2)`` are the true robot positions. ``uniforms (N, K, K)`` (needed
    when ``message_dropout > 0``) decide the losses: a message is lost when its uniform is
    below ``message_dropout``.
    """
    n, k, _ = positions.shape
    heard = np.ones((n, k, k), dtype=bool)
    if communication_radius is not None:
        d = np.hypot(*(positions[:, :, None, :] - positions[:, None, :, :]).transpose(3, 0, 1, 2))
        heard &= d <= communication_radius
    if message_dropout > 0:
        if uniforms is None or uniforms.shape != (n, k, k):
            raise ValueError(f"uniforms must have shape {(n, k, k)} when message_dropout > 0")
        heard &= uniforms >= message_dropout
    heard[:, np.arange(k), np.arange(k)] = True
    return heard
