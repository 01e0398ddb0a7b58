"""Feature extractors for the policy networks.

The observation normalises lengths by L = 75 m, so the last 10-20 m of the approach to
the source are source-relative entries of 0.1-0.3: a tanh MLP resolves them poorly, and
agents trained on the raw vector head well toward the estimate from afar but wander within
~30 m of it. :class:`MagnifiedObs` adds, for every entry x, the soft sign
``x / (|x| + eps)`` (eps = 0.02, i.e. 1.5 m for a length), which keeps small entries'
signs and ratios legible. It is elementwise and knows nothing of the observation layout.

It is defined in :mod:`policies.learned.format` (``--features magnified``; a safe agent file names
it ``"magnified"``, and the loader rebuilds it from there) and importable here too, as legacy
``.zip`` models refer to it by this module's name.
"""

from __future__ import annotations

from policies.learned.format import _magnified_obs

MagnifiedObs = _magnified_obs()

__all__ = ["MagnifiedObs"]
