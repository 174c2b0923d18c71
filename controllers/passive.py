"""Passive damper: a constant coil current."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .base import Controller, check_gain

__all__ = ["PassiveController", "DEFAULT_PASSIVE_CURRENT"]

#: 0 A: the softest setting of the MR damper, the paper's "passive" curve (Fig. 3, eq. 3 with I = 0).
DEFAULT_PASSIVE_CURRENT = 0.0


class PassiveController(Controller):
    """A constant current: eq. (3) with I fixed, i.e. a passive (nonlinear) damper.

    ``current`` [A] in [0, damper.max_current]: 0 A is the softest damper (the paper's passive
    reference), max_current (3 A) the hardest. Reads no observation signal.
    """

    def __init__(self, env: Any, *, current: float = DEFAULT_PASSIVE_CURRENT) -> None:
        super().__init__(env)
        self.current = check_gain("current", current, maximum=self.max_current)

    def _currents(self, columns: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        assert self._batch_size is not None
        return np.full(self._batch_size, self.current)  # eq. (3) at constant I

    def gains(self) -> dict[str, Any]:
        return {"current": self.current}
