"""Mixed skyhook-ADD (SH-ADD, Savaresi & Spelta 2007)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .base import Controller, check_gain

__all__ = ["SHADDController", "DEFAULT_SH_ADD_ALPHA"]

#: Default alpha [s]: SH-ADD switches from skyhook to ADD near omega = 1/alpha. A first choice:
#: the geometric mean of the body (1.19 Hz) and wheel-hop (10.98 Hz) frequencies of Table 1,
#: 3.61 Hz = 22.7 rad/s, i.e. alpha = 1/22.7 = 0.044 s; to be tuned.
#: Tuned: tuned by `python -m benchmarks.tuning` (results/tuning/tuning.md: best a_w with DLC <= passive 0 A on the training roads).
DEFAULT_SH_ADD_ALPHA = 0.6


class SHADDController(Controller):
    """Mixed SH-ADD (Savaresi & Spelta 2007; docs/physics.md), on-off, v = z_s' - z_u':

        if z_s'^2 - alpha^2 z_s''^2 > 0 (slow motion, below ~1/alpha rad/s):
            skyhook:  I = I_max if z_s' v > 0 else 0 A
        else (fast motion):
            ADD:      I = I_max if z_s'' v > 0 else 0 A

    ``alpha`` [s] >= 0 (alpha = 0: pure on-off skyhook wherever z_s' != 0).
    Reads ``body_vel``, ``body_acc`` and ``deflection_rate``. Stateless.
    """

    required_signals = ("body_vel", "body_acc", "deflection_rate")

    def __init__(self, env: Any, *, alpha: float = DEFAULT_SH_ADD_ALPHA) -> None:
        super().__init__(env)
        self.alpha = check_gain("alpha", alpha)

    def _currents(self, columns: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        body_vel = columns["body_vel"]       # z_s'
        body_acc = columns["body_acc"]       # z_s''
        v = columns["deflection_rate"]       # v = z_s' - z_u'
        use_skyhook = body_vel ** 2 - self.alpha ** 2 * body_acc ** 2 > 0.0  # SH-ADD switch
        high = np.where(use_skyhook, body_vel * v > 0.0,    # skyhook on-off: z_s' v > 0
                        body_acc * v > 0.0)                 # ADD: z_s'' v > 0
        return self._on_off(high)

    def gains(self) -> dict[str, Any]:
        return {"alpha": self.alpha}
