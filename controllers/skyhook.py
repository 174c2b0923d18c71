"""Skyhook control (Karnopp 1974), the paper's comparison controller, eq. (28)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .base import Controller, check_choice, check_gain

__all__ = ["SkyhookController", "PAPER_SKYHOOK_C_SKY", "DEFAULT_SKYHOOK_C_SKY", "SKYHOOK_MODES"]

#: c_sky of the paper's comparison (Section 5, Fig. 10) [N s/m].
PAPER_SKYHOOK_C_SKY = 1500.0
#: Default c_sky [N s/m], tuned by `python -m benchmarks.tuning` (results/tuning/tuning.md: best a_w with DLC <= passive 0 A on the training roads).
DEFAULT_SKYHOOK_C_SKY = 3000.0
SKYHOOK_MODES = ("continuous", "on_off")


class SkyhookController(Controller):
    """Skyhook, eq. (28): a damper to the sky, realised by the MR damper where it can be.

    ``mode="continuous"`` (clipped skyhook): desired force F = c_sky z_s' where z_s' v > 0
    (v = z_s' - z_u'), else the minimum (0 A); the desired force is turned into a current by the
    damper's exact inverse ``current_for_force`` and clipped to [0, I_max] (a force beyond the
    3 A curve gives 3 A, a force below the 0 A curve gives 0 A).
    ``mode="on_off"`` (Karnopp's on-off skyhook): I_max where z_s' v > 0, else 0 A.

    Reads ``body_vel`` (z_s') and ``deflection_rate`` (v). Stateless.
    """

    required_signals = ("body_vel", "deflection_rate")

    def __init__(self, env: Any, *, c_sky: float = DEFAULT_SKYHOOK_C_SKY, mode: str = "continuous") -> None:
        super().__init__(env)
        self.c_sky = check_gain("c_sky", c_sky)
        self.mode = check_choice("mode", mode, SKYHOOK_MODES)

    def _currents(self, columns: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        body_vel = columns["body_vel"]      # z_s'
        v = columns["deflection_rate"]      # v = z_s' - z_u'
        active = body_vel * v > 0.0         # eq. (28): the damper can push the sky's way
        if self.mode == "on_off":
            return self._on_off(active)     # eq. (28), on-off: I_max / 0 A
        desired = self.c_sky * body_vel     # eq. (28): f_mr = c_sky z_s'
        return np.where(active, self._realise(desired, v), 0.0)  # else f_mr = minimum: 0 A

    def gains(self) -> dict[str, Any]:
        return {"c_sky": self.c_sky, "mode": self.mode}
