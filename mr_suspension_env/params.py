"""Frozen, validated parameter sets of the quarter car (paper Table 1).

Coordinates are measured from static equilibrium, so gravity enters only through the static tire
load used for tire lift-off and for normalising the dynamic tire force. SI units throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

# The checks live in ``validation``; re-exported here, where they were first defined.
from .validation import check_bool, check_nonnegative, check_positive, check_real

__all__ = ["QuarterCarParams", "check_positive", "check_nonnegative", "check_real"]


@dataclass(frozen=True)
class QuarterCarParams:
    """Quarter-car plant of eqs. (1)-(2); defaults are the paper's Table 1.

    Attributes
    ----------
    sprung_mass : float
        m_s, body mass of one corner [kg]. Table 1: 390 kg.
    unsprung_mass : float
        m_u, wheel, hub and brake mass [kg]. Table 1: 41 kg.
    spring_stiffness : float
        k_s, suspension spring [N/m]. Table 1: 25,000 N/m.
    tire_stiffness : float
        k_t, tire vertical stiffness [N/m]. Table 1: 170,000 N/m.
    tire_damping : float
        c_t, tire damping [N s/m]. The paper has none (0, the default).
    stroke : float
        Half of the suspension travel [m]: the deflection |z_s - z_u| at which the bump stops
        engage (when enabled) and the scale of the working-space reward term and metrics.
        The paper gives no value; 0.1 m is typical of a passenger car.
    bump_stop_stiffness : float
        Stiffness of the elastic bump stops beyond ``stroke`` [N/m] (only with ``bump_stops``).
    bump_stops : bool
        Enable the bump stops (a stiff spring beyond ``stroke``). Off by default: not in the paper.
    tire_lift_off : bool
        Let the tire leave the road: the total contact force (static load plus dynamic part)
        cannot become negative. Off by default: the paper's linear tire also pulls.
    gravity : float
        g [m/s^2], used only for the static tire load (m_s + m_u) g.
    """

    sprung_mass: float = 390.0
    unsprung_mass: float = 41.0
    spring_stiffness: float = 25_000.0
    tire_stiffness: float = 170_000.0
    tire_damping: float = 0.0
    stroke: float = 0.1
    bump_stop_stiffness: float = 250_000.0
    bump_stops: bool = False
    tire_lift_off: bool = False
    gravity: float = 9.81

    def __post_init__(self) -> None:
        for name in ("sprung_mass", "unsprung_mass", "spring_stiffness", "tire_stiffness",
                     "stroke", "bump_stop_stiffness", "gravity"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        object.__setattr__(self, "tire_damping", check_nonnegative("tire_damping", self.tire_damping))
        for name in ("bump_stops", "tire_lift_off"):
            check_bool(name, getattr(self, name))

    @property
    def static_load(self) -> float:
        """Static tire load (m_s + m_u) g [N]."""
        return (self.sprung_mass + self.unsprung_mass) * self.gravity

    @property
    def body_frequency(self) -> float:
        """Undamped body natural frequency sqrt(k_s k_t / (k_s + k_t) / m_s) / 2 pi [Hz]."""
        series = self.spring_stiffness * self.tire_stiffness / (self.spring_stiffness + self.tire_stiffness)
        return math.sqrt(series / self.sprung_mass) / (2.0 * math.pi)

    @property
    def wheel_hop_frequency(self) -> float:
        """Undamped wheel-hop frequency sqrt((k_s + k_t) / m_u) / 2 pi [Hz]."""
        return math.sqrt((self.spring_stiffness + self.tire_stiffness) / self.unsprung_mass) / (2.0 * math.pi)

    @property
    def invariant_frequency(self) -> float:
        """Frequency sqrt(k_t / m_u) / 2 pi [Hz] at which |z_s''/z_r| = k_t / m_s for any damper."""
        return math.sqrt(self.tire_stiffness / self.unsprung_mass) / (2.0 * math.pi)

    def replace(self, **changes: object) -> QuarterCarParams:
        """A copy with some fields changed (validated again); unknown names raise TypeError."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise TypeError(f"unknown QuarterCarParams field(s) {unknown}; known: {sorted(known)}")
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return QuarterCarParams(**values)  # type: ignore[arg-type]
