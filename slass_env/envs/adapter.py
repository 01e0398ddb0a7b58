"""What both environment adapters share: building the core from a config, rendering,
the read-only ground-truth views for evaluation, and pickling."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, cast

import numpy as np

from ..belief.base import Belief
from ..model.config import SLASSConfig
from ..task.core import SLASSCore
from .render import Renderer
from .truth import truth_view


class CoreAdapter:
    """Mixin for an env class with ``metadata["render_modes"]`` and ``["render_fps"]``."""

    metadata: dict[str, Any]  # the env class's
    render_mode: str | None

    def _setup(self, render_mode: str | Mapping | None, config: SLASSConfig | None, config_fields: dict) -> None:
        if isinstance(render_mode, Mapping):  # one dict of fields, as RLlib's env_config: cls(env_config)
            config_fields = {**render_mode, **config_fields}
            render_mode = config_fields.pop("render_mode", None)
        render_mode = cast("str | None", render_mode)  # a mapping's is checked below as any other
        if config is not None and config_fields:
            raise ValueError(f"pass either config or SLASSConfig fields, not both (got {sorted(config_fields)})")
        modes = self.metadata["render_modes"]
        if render_mode is not None and render_mode not in modes:
            raise ValueError(f"render_mode must be one of {modes} or None, got {render_mode!r}")
        if config is not None and not isinstance(config, SLASSConfig):
            raise ValueError(f"config must be a SLASSConfig (or its fields as keywords), got {type(config).__name__}")
        self.config = config if config is not None else SLASSConfig.from_kwargs(**config_fields)
        self.render_mode = render_mode
        self.core = SLASSCore(self.config)
        self._renderer = Renderer(render_mode, self.metadata["render_fps"]) if render_mode else None

    def _draw(self) -> np.ndarray | None:
        if self.core.world is None:
            raise RuntimeError("call reset() before render()")
        assert self._renderer is not None  # render() calls it with a render_mode only
        return self._renderer.draw(self.core)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()

    # ------------------------------------------------------------------ evaluation views
    @property
    def belief(self) -> Belief:
        """The belief object (:class:`slass_env.RBPF` or :class:`slass_env.TwoStageFilter`)."""
        return self.core.belief

    true_robot_positions = truth_view(
        "robot_positions", "Ground truth (K, 2), a read-only copy (for evaluation, not observations)."
    )
    true_source_position = truth_view("source_position", "Ground truth (2,), a read-only copy.")
    stopped = truth_view("stopped", "(K,) robots that have stopped (by the stop rule), a read-only copy.")

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        if self._renderer is not None:  # a matplotlib figure does not pickle: the copy draws anew
            state["_renderer"] = Renderer(cast(str, self.render_mode), self.metadata["render_fps"])
        return state
