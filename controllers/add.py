"""Acceleration-driven damper (ADD, Savaresi et al. 2005)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .base import Controller

__all__ = ["ADDController"]


class ADDController(Controller):
    """ADD (Savaresi, Silani & Bittanti 2005; docs/physics.md), on-off:

        I = I_max  if z_s'' v > 0,   else 0 A,      v = z_s' - z_u'.

    It has no gain: the two damping levels are the damper's 3 A and 0 A curves.
    Reads ``body_acc`` (z_s'') and ``deflection_rate`` (v). Stateless.
    """

    required_signals = ("body_acc", "deflection_rate")

    def __init__(self, env: Any) -> None:
        super().__init__(env)

    def _currents(self, columns: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        # ADD: high damping when z_s'' v > 0, else low
        return self._on_off(columns["body_acc"] * columns["deflection_rate"] > 0.0)
