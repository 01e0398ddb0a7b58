"""The studies beyond ``slass compare``'s grid, each a short definition (:class:`.base.Study`)
run by one runner (:mod:`.runner`, ``slass study NAME``) on compare's machinery."""

from __future__ import annotations

from .base import Study
from .decentralised import STUDY as DECENTRALISED
from .learned import STUDY as LEARNED
from .nlos import STUDY as NLOS
from .recovery import STUDY as RECOVERY
from .safety import STUDY as SAFETY
from .team_size import STUDY as TEAM_SIZE
from .two_stage_budget import STUDY as TWO_STAGE_BUDGET

#: Every study, by its name on the command line.
STUDIES: dict[str, Study] = {
    s.name: s for s in (TEAM_SIZE, NLOS, RECOVERY, TWO_STAGE_BUDGET, DECENTRALISED, LEARNED, SAFETY)
}

__all__ = ["STUDIES", "Study"]
