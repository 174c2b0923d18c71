"""The vehicle description: a rigid body on corners, each a quarter car's strut, wheel and tyre.

A vehicle is its corners and the body's inertias. Corner i sits at x_i ahead of the centre of
gravity and y_i to its left, and carries a :class:`QuarterCarParams` whose ``sprung_mass`` is
the corner's static share of the body (so its static tyre load, stroke, springs, tyre, stops
and lift-off are the quarter car's). The body's heave z, pitch theta (nose down positive) and
roll phi (right side down positive) move the corner by the small-angle kinematics

    z_i = z - x_i theta + y_i phi,   J_i = [1, -x_i, y_i]

and the equations of motion are M q'' = sum_i J_i^T F_i (F_i the upward strut force at corner
i) for the body, M = diag(m_s, I_pitch, I_roll), and each wheel's own quarter-car equation.
The quarter car is the vehicle of one corner at the centre of gravity; the half car has two
(front, rear) and heave and pitch; the full car four (FL, FR, RL, RR) and heave, pitch, roll.

The corner loads must balance about the centre of gravity (sum m_i x_i = sum m_i y_i = 0):
the description is then in static equilibrium with every coordinate at zero. SI units.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import NDArray

from ..params import QuarterCarParams
from ..validation import check_positive, check_real

__all__ = ["Corner", "VehicleParams", "BODY_DOFS", "quarter_car", "half_car", "full_car",
           "ikenaga_full_car", "VEHICLE_PRESETS", "vehicle_preset"]

#: The body's degrees of freedom by number of corners.
BODY_DOFS: dict[int, tuple[str, ...]] = {1: ("heave",), 2: ("heave", "pitch"),
                                         4: ("heave", "pitch", "roll")}
_CORNER_NAMES: dict[int, tuple[str, ...]] = {1: ("",), 2: ("f", "r"), 4: ("fl", "fr", "rl", "rr")}


@dataclass(frozen=True)
class Corner:
    """One corner: its position and its quarter car.

    Attributes
    ----------
    x : float
        Longitudinal position ahead of the centre of gravity [m] (front axle: a > 0).
    y : float
        Lateral position left of the centre of gravity [m] (left track: t/2 > 0).
    params : QuarterCarParams
        The corner's quarter car; ``sprung_mass`` is the body's static load on this corner [kg].
    """

    x: float
    y: float
    params: QuarterCarParams

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", check_real("x", self.x))
        object.__setattr__(self, "y", check_real("y", self.y))
        if not isinstance(self.params, QuarterCarParams):
            raise TypeError(f"a corner's params must be a QuarterCarParams, got {type(self.params).__name__}")


@dataclass(frozen=True)
class VehicleParams:
    """A vehicle: its corners and the body's inertias about the centre of gravity.

    Attributes
    ----------
    corners : tuple of Corner
        One (quarter car), two (front, rear; y = 0) or four (FL, FR, RL, RR) corners.
    pitch_inertia : float or None
        I_pitch about the lateral axis [kg m^2]; required with two or four corners.
    roll_inertia : float or None
        I_roll about the longitudinal axis [kg m^2]; required with four corners.
    seat : tuple of float
        (x, y) of the seat [m] where comfort is measured (default here: the centre of gravity;
        the presets put it at the driver's seat).
    """

    corners: tuple[Corner, ...]
    pitch_inertia: float | None = None
    roll_inertia: float | None = None
    seat: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        corners = tuple(self.corners)
        if len(corners) not in BODY_DOFS or not all(isinstance(c, Corner) for c in corners):
            raise ValueError(f"a vehicle has 1, 2 or 4 Corner objects (quarter, half, full car), got {self.corners!r}")
        object.__setattr__(self, "corners", corners)
        dofs = self.dofs
        for name, needed in (("pitch_inertia", "pitch" in dofs), ("roll_inertia", "roll" in dofs)):
            value = getattr(self, name)
            if needed:
                object.__setattr__(self, name, check_positive(name, value))
            elif value is not None:
                raise ValueError(f"{name} applies to vehicles with {'pitch' if name[0] == 'p' else 'roll'}; "
                                 f"this one has {dofs}: leave it None")
        if len(corners) == 1 and (corners[0].x != 0.0 or corners[0].y != 0.0):
            raise ValueError("the one corner of a quarter car sits at the centre of gravity (x = y = 0)")
        if len(corners) == 2 and any(c.y != 0.0 for c in corners):
            raise ValueError("a half car's corners lie on its centre line (y = 0)")
        if len(corners) == 2 and not corners[0].x > 0.0 > corners[1].x:
            raise ValueError(f"a half car's corners are front (x > 0) then rear (x < 0), got x = "
                             f"{corners[0].x}, {corners[1].x}")
        if len(corners) == 4:
            fl, fr, rl, rr = corners
            if not (fl.x > 0.0 and fr.x > 0.0 and rl.x < 0.0 and rr.x < 0.0
                    and fl.y > 0.0 > fr.y and rl.y > 0.0 > rr.y):
                raise ValueError("a full car's corners are FL, FR, RL, RR: front x > 0, rear x < 0, left y > 0, "
                                 "right y < 0")
            if fl.x != fr.x or rl.x != rr.x:
                raise ValueError("a full car's left and right wheels of an axle share their x (one axle each)")
        moment_x = sum(c.params.sprung_mass * c.x for c in corners)
        moment_y = sum(c.params.sprung_mass * c.y for c in corners)
        scale = self.sprung_mass * max(1.0, max(abs(c.x) + abs(c.y) for c in corners))
        if abs(moment_x) > 1e-9 * scale or abs(moment_y) > 1e-9 * scale:
            raise ValueError(f"the corner loads do not balance about the centre of gravity: sum m_i x_i = "
                             f"{moment_x:.6g} kg m, sum m_i y_i = {moment_y:.6g} kg m; set each corner's "
                             "sprung_mass to its static share of the body")
        seat = tuple(self.seat)
        if len(seat) != 2:
            raise ValueError(f"seat must be (x, y) [m], got {self.seat!r}")
        seat = (check_real("seat x", seat[0]), check_real("seat y", seat[1]))
        if "pitch" not in dofs and seat[0] != 0.0 or "roll" not in dofs and seat[1] != 0.0:
            raise ValueError(f"seat {seat} moves along an axis this vehicle ({dofs}) does not rotate about")
        object.__setattr__(self, "seat", seat)

    @property
    def dofs(self) -> tuple[str, ...]:
        """The body's degrees of freedom ('heave', then 'pitch', then 'roll')."""
        return BODY_DOFS[len(self.corners)]

    @property
    def corner_names(self) -> tuple[str, ...]:
        """Suffixes of the corners' signals: '' (quarter car), 'f', 'r' or 'fl', 'fr', 'rl', 'rr'."""
        return _CORNER_NAMES[len(self.corners)]

    @property
    def sprung_mass(self) -> float:
        """m_s, the body's mass: the sum of the corners' shares [kg]."""
        return sum(c.params.sprung_mass for c in self.corners)

    @property
    def wheelbase(self) -> float:
        """L = a + b [m] (0 for the quarter car)."""
        xs = [c.x for c in self.corners]
        return max(xs) - min(xs)

    @property
    def axle_lag(self) -> tuple[float, ...]:
        """Distance of each corner behind the front axle [m] (0 at the front)."""
        front = max(c.x for c in self.corners)
        return tuple(front - c.x for c in self.corners)

    @property
    def kinematics(self) -> NDArray[np.float64]:
        """J (corners, dofs): row c is [1, -x_c, y_c] over the body's degrees of freedom, so that
        the body's height at corner c is z_c = J_c (z, theta, phi) (small angles)."""
        return np.array([[1.0, -c.x, c.y][:len(self.dofs)] for c in self.corners])

    @property
    def tracks(self) -> tuple[int, ...]:
        """The wheel track of each corner: 0 left (or the only track), 1 right."""
        return tuple(1 if c.y < 0.0 else 0 for c in self.corners)

    def decoupled(self) -> VehicleParams:
        """The same vehicle with the decoupling inertias I_pitch = m_s a b and I_roll = m_s (t/2)^2,
        for which the body is dynamically a point mass at each corner (with equal corner loads, and
        with left and right on the same road, each corner moves as its own quarter car)."""
        m = self.sprung_mass
        front, rear = max(c.x for c in self.corners), -min(c.x for c in self.corners)
        pitch = m * front * rear if "pitch" in self.dofs else None
        roll = m * max(c.y for c in self.corners) ** 2 if "roll" in self.dofs else None
        return replace(self, pitch_inertia=pitch, roll_inertia=roll)

    def replace(self, **changes: object) -> VehicleParams:
        """A copy with some fields changed (validated again); unknown names raise TypeError."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise TypeError(f"unknown VehicleParams field(s) {unknown}; known: {sorted(known)}")
        return replace(self, **changes)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------ presets

#: Body inertias of a mid-size passenger car (Ikenaga, Lewis, Campos and Davis, "Active
#: suspension control of ground vehicle based on a full-vehicle model", Proc. American Control
#: Conference 2000, pp. 4019-4024, as quoted in the literature): I_pitch 2460 kg m^2, I_roll
#: 460 kg m^2. The
#: defaults put the paper's Table 1 quarter car at every corner: equal corner loads put the
#: centre of gravity mid-wheelbase, on a 2.8 m wheelbase and a 1.5 m track.
DEFAULT_WHEELBASE = 2.8   # [m]
DEFAULT_TRACK = 1.5       # [m]
DEFAULT_PITCH_INERTIA = 2460.0  # [kg m^2], full car
DEFAULT_ROLL_INERTIA = 460.0    # [kg m^2]
#: The driver's seat of the full car (left-hand drive), where comfort is measured by default:
#: at the centre of gravity lengthwise, midway between the centre line and the left wheels
#: (an assumed layout, not a measured one; ``seat=(0, 0)`` measures at the centre of gravity).
DEFAULT_DRIVER_SEAT = (0.0, DEFAULT_TRACK / 4.0)  # [m]


def quarter_car(params: QuarterCarParams | None = None) -> VehicleParams:
    """The quarter car as a one-corner vehicle (Table 1 by default)."""
    return VehicleParams((Corner(0.0, 0.0, params or QuarterCarParams()),))


def half_car(corner: QuarterCarParams | None = None, wheelbase: float = DEFAULT_WHEELBASE,
             pitch_inertia: float = DEFAULT_PITCH_INERTIA / 2.0, seat_x: float = 0.0) -> VehicleParams:
    """Front and rear corners, each the Table 1 quarter car (780 kg of body), half the full car's
    pitch inertia (1230 kg m^2), the centre of gravity mid-wheelbase; the driver's seat over the
    centre of gravity (``seat_x`` [m] ahead of it otherwise)."""
    p = corner or QuarterCarParams()
    half = 0.5 * check_positive("wheelbase", wheelbase)
    return VehicleParams((Corner(half, 0.0, p), Corner(-half, 0.0, p)),
                         pitch_inertia=pitch_inertia, seat=(seat_x, 0.0))


def full_car(corner: QuarterCarParams | None = None, wheelbase: float = DEFAULT_WHEELBASE,
             track: float = DEFAULT_TRACK, pitch_inertia: float = DEFAULT_PITCH_INERTIA,
             roll_inertia: float = DEFAULT_ROLL_INERTIA,
             seat: tuple[float, float] = DEFAULT_DRIVER_SEAT) -> VehicleParams:
    """Four Table 1 quarter cars (1560 kg of body) on a 2.8 m x 1.5 m footprint, with Ikenaga et
    al.'s (2000) body inertias (module constants); comfort at the driver's seat."""
    p = corner or QuarterCarParams()
    a = 0.5 * check_positive("wheelbase", wheelbase)
    t = 0.5 * check_positive("track", track)
    return VehicleParams((Corner(a, t, p), Corner(a, -t, p), Corner(-a, t, p), Corner(-a, -t, p)),
                         pitch_inertia=pitch_inertia, roll_inertia=roll_inertia, seat=seat)


def ikenaga_full_car() -> VehicleParams:
    """The full car of Ikenaga et al. (2000), with the values of their parameter table as the
    ride-control literature quotes them (the paper itself is not in the project's sources): body 1460 kg, I_pitch 2460 kg m^2, I_roll 460 kg m^2, a 1.011 m, b 1.803 m, track
    1.522 m; front corner: wheel 40 kg, spring 19,960 N/m; rear: wheel 35.5 kg, spring 17,500 N/m;
    tyres 175,500 N/m. The body mass is split over the corners by the lever rule (CG balance).
    The struts are the env's damper (the paper's linear dampers of 1290 / 1620 N s/m are
    ``LinearDamper`` values a user may pass)."""
    m, a, b, half_track = 1460.0, 1.011, 1.803, 0.761
    front_share = 0.5 * m * b / (a + b)
    rear_share = 0.5 * m * a / (a + b)
    front = QuarterCarParams(sprung_mass=front_share, unsprung_mass=40.0, spring_stiffness=19_960.0,
                             tire_stiffness=175_500.0)
    rear = QuarterCarParams(sprung_mass=rear_share, unsprung_mass=35.5, spring_stiffness=17_500.0,
                            tire_stiffness=175_500.0)
    return VehicleParams((Corner(a, half_track, front), Corner(a, -half_track, front),
                          Corner(-b, half_track, rear), Corner(-b, -half_track, rear)),
                         pitch_inertia=2460.0, roll_inertia=460.0, seat=(0.0, half_track / 2.0))


#: Named vehicles (``vehicle="..."`` in the envs).
VEHICLE_PRESETS = {"half": half_car, "full": full_car, "ikenaga-full": ikenaga_full_car}


def vehicle_preset(name: str) -> VehicleParams:
    """The preset ``name`` of VEHICLE_PRESETS."""
    if name not in VEHICLE_PRESETS:
        raise ValueError(f"unknown vehicle {name!r}; known: {sorted(VEHICLE_PRESETS)}")
    return VEHICLE_PRESETS[name]()

