"""Groundhook control (Valasek et al. 1997): skyhook's mirror image, for the tire load."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .base import Controller, check_choice, check_gain

__all__ = ["GroundhookController", "DEFAULT_GROUNDHOOK_C_GND", "GROUNDHOOK_MODES"]

#: Default c_gnd [N s/m], tuned by `python -m benchmarks.tuning` (results/tuning/tuning.md: best a_w with DLC <= passive 0 A on the training roads). (Groundhook serves road holding: no c_gnd beats passive
#: 0 A on comfort; this is the best a_w among the gains that keep the DLC constraint.)
DEFAULT_GROUNDHOOK_C_GND = 1000.0
GROUNDHOOK_MODES = ("continuous", "on_off")


class GroundhookController(Controller):
    """Groundhook (Valasek et al. 1997; docs/physics.md): a damper between the wheel and the ground, realised by the MR damper.

    The force on the wheel from the MR damper is +F (eq. 2), so a ground damper -c_gnd z_u' on the
    wheel asks for F = -c_gnd z_u'. The damper can give it only where F and v have the same sign:

    ``mode="continuous"``: desired F = -c_gnd z_u' where -z_u' v > 0, else the minimum (0 A),
    realised by ``current_for_force`` (clipped to [0, I_max]).
    ``mode="on_off"``: I_max where -z_u' v > 0, else 0 A.

    Reads ``wheel_vel`` (z_u') and ``deflection_rate`` (v = z_s' - z_u'). Stateless.
    """

    required_signals = ("wheel_vel", "deflection_rate")

    def __init__(self, env: Any, *, c_gnd: float = DEFAULT_GROUNDHOOK_C_GND, mode: str = "continuous") -> None:
        super().__init__(env)
        self.c_gnd = check_gain("c_gnd", c_gnd)
        self.mode = check_choice("mode", mode, GROUNDHOOK_MODES)

    def _currents(self, columns: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        wheel_vel = columns["wheel_vel"]    # z_u'
        v = columns["deflection_rate"]      # v = z_s' - z_u'
        active = -wheel_vel * v > 0.0       # groundhook condition: -z_u' v > 0
        if self.mode == "on_off":
            return self._on_off(active)
        desired = -self.c_gnd * wheel_vel   # F = -c_gnd z_u' (ground damper on the wheel)
        return np.where(active, self._realise(desired, v), 0.0)  # else the minimum: 0 A

    def gains(self) -> dict[str, Any]:
        return {"c_gnd": self.c_gnd, "mode": self.mode}
