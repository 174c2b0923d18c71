"""Hybrid skyhook-groundhook control (Goncalves & Ahmadian 2003)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .base import Controller, check_gain

__all__ = ["HybridController", "DEFAULT_HYBRID_GAIN", "DEFAULT_HYBRID_ALPHA"]

#: Default G [N s/m] and alpha, tuned by `python -m benchmarks.tuning` (results/tuning/tuning.md: best a_w with DLC <= passive 0 A on the training roads). The optimum is alpha = 1 (pure skyhook): on comfort the
#: groundhook share never pays on these roads.
DEFAULT_HYBRID_GAIN = 4000.0
DEFAULT_HYBRID_ALPHA = 1.0


class HybridController(Controller):
    """Hybrid control (Goncalves & Ahmadian 2003; docs/physics.md), realised by the MR damper:

        F = G [alpha s_sky + (1 - alpha) s_gnd],
        s_sky = z_s'   if z_s' v >= 0 else 0,       s_gnd = -z_u'  if -z_u' v >= 0 else 0,

    v = z_s' - z_u'. The desired F goes through ``current_for_force`` (clipped to [0, I_max]);
    F = 0 gives the minimum, 0 A. alpha = 1 is continuous skyhook with c_sky = G, alpha = 0
    groundhook with c_gnd = G.

    Reads ``body_vel``, ``wheel_vel`` and ``deflection_rate``. Stateless.
    """

    required_signals = ("body_vel", "wheel_vel", "deflection_rate")

    def __init__(self, env: Any, *, gain: float = DEFAULT_HYBRID_GAIN,
                 alpha: float = DEFAULT_HYBRID_ALPHA) -> None:
        super().__init__(env)
        self.gain = check_gain("gain", gain)
        self.alpha = check_gain("alpha", alpha, maximum=1.0)

    def _currents(self, columns: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        body_vel = columns["body_vel"]                              # z_s'
        wheel_vel = columns["wheel_vel"]                            # z_u'
        v = columns["deflection_rate"]                              # v = z_s' - z_u'
        s_sky = np.where(body_vel * v >= 0.0, body_vel, 0.0)        # s_sky = z_s' if z_s' v >= 0
        s_gnd = np.where(-wheel_vel * v >= 0.0, -wheel_vel, 0.0)    # s_gnd = -z_u' if -z_u' v >= 0
        desired = self.gain * (self.alpha * s_sky + (1.0 - self.alpha) * s_gnd)  # F = G [...]
        # F = 0 (neither term active) must give the minimum: 0 A, whatever the sliver near v = 0
        return np.where(desired != 0.0, self._realise(desired, v), 0.0)

    def gains(self) -> dict[str, Any]:
        return {"gain": self.gain, "alpha": self.alpha}
