"""The controller registry: every named controller of the benchmark, the tuner, the paper figures
and the trainer, in one place.

A :class:`ControllerSpec` names a law with fixed settings (``"skyhook-paper"`` is the skyhook law
with the paper's gain): ``spec.make(env, **gains)`` builds it, the given gains overriding the
spec's defaults; ``spec.factory(**gains)`` is the one-argument ``make_policy(env)`` that
``evaluate_policy_on_suite`` takes. ``spec.grid`` is the tuner's search grid (None: not tuned),
``spec.preview`` whether the policy reads the road ahead (a preview observation), so a benchmark
can build the env it needs and report it beside the laws that do not.

``get(name)`` raises a ``KeyError`` listing the known names; a gain the law does not take raises a
``TypeError`` listing the gains it does. New controllers join with :func:`register` (their
module calls it once, or an entry is added to ``_builtin``).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

from controllers.add import ADDController
from controllers.groundhook import GroundhookController
from controllers.hybrid import HybridController
from controllers.lqr import DEFAULT_LQR_WEIGHTS, ClippedLQRController
from controllers.modal_skyhook import ModalSkyhookController
from controllers.mpc import MPCController
from controllers.passive import PassiveController
from controllers.per_corner import PerCornerController, vehicle_kind
from controllers.preview_lqr import PreviewLQRController
from controllers.sensitivity import PAPER_SENSITIVITY_MU1, PAPER_SENSITIVITY_MU2, SensitivityController
from controllers.sh_add import SHADDController
from controllers.skyhook import PAPER_SKYHOOK_C_SKY, SkyhookController
from controllers.vehicle_lqr import DEFAULT_VEHICLE_LQR_WEIGHTS, VehicleLQRController, VehiclePreviewLQRController

__all__ = ["ControllerSpec", "PolicyFactory", "REGISTRY", "register", "get", "names", "factory",
           "CLASSICAL", "ALL_VEHICLES", "VEHICLE_TUNED_GAINS"]

#: ``make_policy(env) -> policy`` (the argument of ``evaluate_policy_on_suite``).
PolicyFactory = Callable[[Any], Any]
#: ``build(env, **gains) -> policy``.
ControllerBuilder = Callable[..., Any]


@dataclass(frozen=True)
class ControllerSpec:
    """A named controller: ``build(env, **gains)`` with ``default_gains``; ``gains`` names every
    keyword ``build`` takes (None: read from ``law``'s keyword-only constructor arguments)."""

    name: str
    law: type
    description: str
    default_gains: Mapping[str, Any] = field(default_factory=dict)
    grid: Mapping[str, Sequence[Any]] | None = None
    preview: bool = False
    build: ControllerBuilder | None = None
    gains: tuple[str, ...] | None = None
    #: observation entries the law reads beyond the benchmark's, and the env options they need
    observation_extra: tuple[str, ...] = ()
    env_options: Mapping[str, Any] = field(default_factory=dict)
    #: run by the benchmark only when named (``--policies``): too slow for every run
    optional: bool = False
    #: the vehicles it runs on: the quarter car, and, at every corner (``PerCornerController``),
    #: the half and full car
    vehicles: tuple[str, ...] = ("quarter",)
    #: a law of the whole vehicle (built on the vehicle's env itself, not at every corner)
    whole_vehicle: bool = False
    #: per vehicle: the gains tuned on it (over ``default_gains``) and the tuner's grid there
    #: (instead of ``grid``)
    vehicle_gains: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    vehicle_grids: Mapping[str, Mapping[str, Sequence[Any]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "default_gains", MappingProxyType(dict(self.default_gains)))
        object.__setattr__(self, "env_options", MappingProxyType(dict(self.env_options)))
        if self.grid is not None:
            object.__setattr__(self, "grid", MappingProxyType({k: tuple(v) for k, v in self.grid.items()}))
        if self.gains is None:
            keywords = tuple(name for name, p in inspect.signature(self.law).parameters.items()
                             if p.kind is inspect.Parameter.KEYWORD_ONLY)
            object.__setattr__(self, "gains", keywords)
        self._check(dict(self.default_gains))
        self._check(dict(self.grid or {}))
        for name in ("vehicle_gains", "vehicle_grids"):
            table = {vehicle: MappingProxyType({k: tuple(v) if name == "vehicle_grids" else v for k, v in values.items()})
                     for vehicle, values in getattr(self, name).items()}
            unknown = sorted(set(table) - set(self.vehicles))
            if unknown:
                raise ValueError(f"controller {self.name!r}: {name} for {unknown}, which it does not run on")
            for values in table.values():
                self._check(dict(values))
            object.__setattr__(self, name, MappingProxyType(table))

    def defaults_for(self, vehicle: str) -> dict[str, Any]:
        """The default gains on ``vehicle``: ``default_gains``, then those tuned on it."""
        return {**self.default_gains, **self.vehicle_gains.get(vehicle, {})}

    def grid_for(self, vehicle: str) -> Mapping[str, Sequence[Any]] | None:
        """The tuner's grid on ``vehicle`` (None: not tuned there)."""
        if vehicle not in self.vehicles:
            return None
        return self.vehicle_grids.get(vehicle, self.grid)

    def _check(self, gains: Mapping[str, Any]) -> None:
        unknown = sorted(set(gains) - set(self.gains or ()))
        if unknown:
            raise TypeError(f"controller {self.name!r} takes the gains {list(self.gains or ())}, "
                            f"not {unknown}")

    def make(self, env: Any, **gains: Any) -> Any:
        """The policy on ``env``: the defaults, overridden by ``gains``; on a half or full car,
        the law at every corner."""
        self._check(gains)
        kind = vehicle_kind(env)
        merged = {**self.defaults_for(kind), **gains}
        if kind not in self.vehicles:
            raise ValueError(f"controller {self.name!r} runs on the {' and '.join(self.vehicles)} car, not the "
                             f"{kind} car; on the {kind} car: {names(vehicle=kind)}")
        builder = self.build or self.law
        if kind != "quarter" and not self.whole_vehicle:
            return PerCornerController(env, builder, **merged)
        return builder(env, **merged)

    def factory(self, **gains: Any) -> PolicyFactory:
        """``make_policy(env)`` with these gains (checked now, not at the first call)."""
        self._check(gains)
        return lambda env: self.make(env, **gains)

    def env_kwargs(self, observation: Sequence[str]) -> dict[str, Any]:
        """Env options of a benchmark env observing ``observation`` that this law can run in:
        its extra observation entries appended, its env options added."""
        extra = tuple(name for name in self.observation_extra if name not in observation)
        return {"observation": (*observation, *extra), **self.env_options}


REGISTRY: dict[str, ControllerSpec] = {}


def register(spec: ControllerSpec) -> ControllerSpec:
    """Add ``spec`` under its name; a name already taken raises ``ValueError``."""
    if spec.name in REGISTRY:
        raise ValueError(f"controller name {spec.name!r} is already registered")
    REGISTRY[spec.name] = spec
    return spec


def get(name: str) -> ControllerSpec:
    """The spec registered as ``name``; an unknown name raises ``KeyError`` listing the known ones."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown controller {name!r}; known: {names()}") from None


def names(*, preview: bool | None = None, optional: bool | None = None, vehicle: str | None = None) -> list[str]:
    """Registered names in registration order (only those with ``spec.preview == preview``,
    ``spec.optional == optional`` and ``vehicle`` in ``spec.vehicles`` if given)."""
    return [n for n, s in REGISTRY.items() if (preview is None or s.preview == preview)
            and (optional is None or s.optional == optional) and (vehicle is None or vehicle in s.vehicles)]


def factory(name: str, **gains: Any) -> PolicyFactory:
    """``get(name).factory(**gains)``."""
    return get(name).factory(**gains)


def _clipped_lqr(env: Any, **weights: float) -> ClippedLQRController | VehicleLQRController:
    """The clipped LQR with ``weights`` (per LQR cost term) over DEFAULT_LQR_WEIGHTS; on a half or
    full car the whole vehicle's, over DEFAULT_VEHICLE_LQR_WEIGHTS."""
    if vehicle_kind(env) != "quarter":
        return VehicleLQRController(env, weights={**DEFAULT_VEHICLE_LQR_WEIGHTS, **weights})
    return ClippedLQRController(env, weights={**DEFAULT_LQR_WEIGHTS, **weights})


def _preview_lqr(env: Any, preview_time: float | None = None,
                 **weights: float) -> PreviewLQRController | VehiclePreviewLQRController:
    """The preview LQR with ``weights`` (per LQR cost term) over DEFAULT_LQR_WEIGHTS; on a half or
    full car the whole vehicle's (the camera's road and, for the rear wheels, the front's)."""
    if vehicle_kind(env) != "quarter":
        return VehiclePreviewLQRController(env, weights={**DEFAULT_VEHICLE_LQR_WEIGHTS, **weights},
                                           preview_time=preview_time)
    return PreviewLQRController(env, weights={**DEFAULT_LQR_WEIGHTS, **weights}, preview_time=preview_time)


def _wheelbase_preview_lqr(env: Any, **weights: float) -> VehiclePreviewLQRController:
    """The vehicle's LQR with the rear wheels' road from the front wheels' only (no camera)."""
    return VehiclePreviewLQRController(env, weights={**DEFAULT_VEHICLE_LQR_WEIGHTS, **weights}, preview_time=0.0)


#: Every vehicle: the laws that read only their own corner's signals.
ALL_VEHICLES = ("quarter", "half", "full")
#: The vehicle LQR's tuning grid (the force weight as well: the full car needs one)
_VEHICLE_LQR_GRID: Mapping[str, Sequence[float]] = MappingProxyType({
    "deflection": (1e2, 1e3, 1e4), "tire_deflection": (1.0, 1e2, 1e4), "force": (1e-8, 1e-7, 1e-6)})


def _builtin() -> None:
    for current in (0, 1, 3):
        register(ControllerSpec(f"passive-{current}A", PassiveController,
                                f"constant {current} A (the MR damper as a passive one)",
                                {"current": float(current)}, vehicles=ALL_VEHICLES))
    register(ControllerSpec(
        "skyhook", SkyhookController, "continuous skyhook, tuned gain",
        grid={"c_sky": (250.0, 500.0, 1000.0, 1500.0, 2000.0, 3000.0, 4000.0, 6000.0, 8000.0)},
        vehicles=ALL_VEHICLES))
    register(ControllerSpec("skyhook-paper", SkyhookController, "continuous skyhook, the paper's gain",
                            {"c_sky": PAPER_SKYHOOK_C_SKY}, vehicles=ALL_VEHICLES))
    register(ControllerSpec("skyhook-on-off", SkyhookController, "on-off skyhook, tuned gain",
                            {"mode": "on_off"}, vehicles=ALL_VEHICLES))
    register(ControllerSpec(
        "modal-skyhook", ModalSkyhookController, "sky-dampers on heave, pitch and roll, allocated to the struts, tuned",
        vehicles=("half", "full"), whole_vehicle=True,
        vehicle_grids={"half": {"zeta_heave": (0.1, 0.2, 0.3, 0.5, 0.7), "zeta_pitch": (0.0, 0.1, 0.3, 0.5, 0.7)},
                       "full": {"zeta_heave": (0.1, 0.2, 0.3, 0.5, 0.7), "zeta_pitch": (0.0, 0.1, 0.3, 0.5, 0.7),
                                "zeta_roll": (0.0, 0.3, 0.7)}}))
    register(ControllerSpec("groundhook", GroundhookController, "continuous groundhook, tuned gain",
                            grid={"c_gnd": (100.0, 250.0, 500.0, 1000.0, 1500.0, 2000.0, 3000.0)},
                            vehicles=ALL_VEHICLES))
    register(ControllerSpec("hybrid", HybridController, "skyhook-groundhook blend, tuned",
                            grid={"gain": (500.0, 1000.0, 2000.0, 4000.0, 8000.0),
                                  "alpha": (0.25, 0.5, 0.75, 0.9, 1.0)}, vehicles=ALL_VEHICLES))
    register(ControllerSpec("add", ADDController, "acceleration-driven damper (on-off)",
                            vehicles=ALL_VEHICLES))
    register(ControllerSpec("sh-add", SHADDController, "mixed skyhook-ADD, tuned",
                            grid={"alpha": (0.01, 0.02, 0.044, 0.08, 0.15, 0.3, 0.6, 1.2)},
                            vehicles=ALL_VEHICLES))
    register(ControllerSpec(
        "clipped-lqr", ClippedLQRController, "LQR of the linearised car, clipped to the damper, tuned",
        grid={"deflection": (1.0, 10.0, 1e2, 1e3, 1e4),
              "tire_deflection": (1.0, 10.0, 1e2, 1e3, 1e4, 1e5)},
        build=_clipped_lqr, gains=tuple(DEFAULT_LQR_WEIGHTS), vehicles=ALL_VEHICLES, whole_vehicle=True,
        vehicle_grids={vehicle: _VEHICLE_LQR_GRID for vehicle in ("half", "full")}))
    # mu1 from the paper's 0.5 up: with mu1 = mu2 = 0 the current never leaves 0 A and the law is
    # switched off, and on these roads comfort only improves as the law is weakened towards that
    # (passive 0 A), so the optimum sits at the grid's lower edge by construction
    register(ControllerSpec("sensitivity", SensitivityController, "the paper's sensitivity law, tuned",
                            grid={"mu1": (0.5, 5.0, 50.0, 500.0), "mu2": (0.0, 5.0, 25.0, 100.0, 400.0),
                                  "velocity": ("signed", "absolute")}, vehicles=ALL_VEHICLES))
    register(ControllerSpec("sensitivity-paper", SensitivityController,
                            "the paper's sensitivity law, the paper's gains",
                            {"mu1": PAPER_SENSITIVITY_MU1, "mu2": PAPER_SENSITIVITY_MU2}, vehicles=ALL_VEHICLES))
    # the road ahead: 0.5 s at 10 ms spacing resolves the feedforward kernel's 10 Hz wheel mode
    register(ControllerSpec(
        "preview-lqr", PreviewLQRController, "clipped LQR with 0.5 s of road preview (feedforward)",
        preview=True, build=_preview_lqr, gains=(*DEFAULT_LQR_WEIGHTS, "preview_time"),
        observation_extra=("tire_deflection", "road_velocity", "road_velocity_preview"),
        env_options={"preview_time": 0.5, "preview_points": 50}, vehicles=ALL_VEHICLES, whole_vehicle=True))
    register(ControllerSpec(
        "wheelbase-preview-lqr", VehiclePreviewLQRController,
        "the vehicle's clipped LQR with each rear wheel's road from its front wheel (no camera)",
        preview=True, build=_wheelbase_preview_lqr, gains=tuple(DEFAULT_LQR_WEIGHTS),
        observation_extra=("tire_deflection", "road_velocity"), vehicles=("half", "full"), whole_vehicle=True))
    register(ControllerSpec(
        "mpc", MPCController, "receding-horizon optimum over 0.1 s of preview (CasADi, IPOPT)",
        {"horizon": 0.1}, preview=True, optional=True,
        observation_extra=("body_pos", "wheel_pos", "road_height", "road_velocity", "road_preview",
                           "road_velocity_preview"),
        env_options={"preview_time": 0.1, "preview_points": 20}))


#: The gains tuned on the half and full car (``python -m benchmarks.tuning --vehicle half|full``,
#: recorded in results/tuning-half/ and results/tuning-full/): each vehicle runs its own.
VEHICLE_TUNED_GAINS: Mapping[str, Mapping[str, Mapping[str, Any]]] = MappingProxyType({
    "skyhook": {"half": {"c_sky": 3000.0}, "full": {"c_sky": 4000.0}},
    "modal-skyhook": {"half": {"zeta_heave": 0.5, "zeta_pitch": 0.5},
                      "full": {"zeta_heave": 0.7, "zeta_pitch": 0.5, "zeta_roll": 0.7}},
    "groundhook": {"half": {"c_gnd": 1500.0}, "full": {"c_gnd": 1000.0}},
    "hybrid": {"half": {"gain": 4000.0, "alpha": 1.0}, "full": {"gain": 4000.0, "alpha": 1.0}},
    "sh-add": {"half": {"alpha": 0.3}, "full": {"alpha": 0.3}},
    "sensitivity": {"half": {"mu1": 5.0, "mu2": 0.0, "velocity": "signed"},
                    "full": {"mu1": 5.0, "mu2": 0.0, "velocity": "signed"}},
    # the half car's tuned LQR weights (over DEFAULT_VEHICLE_LQR_WEIGHTS), for its preview laws too
    # as on the quarter car; the full car's are not tuned yet
    "clipped-lqr": {"half": {"deflection": 100.0, "tire_deflection": 1.0, "force": 1e-8}},
    "preview-lqr": {"half": {"deflection": 100.0, "tire_deflection": 1.0, "force": 1e-8}},
    "wheelbase-preview-lqr": {"half": {"deflection": 100.0, "tire_deflection": 1.0, "force": 1e-8}},
})

_builtin()
for _name, _gains in VEHICLE_TUNED_GAINS.items():
    REGISTRY[_name] = replace(REGISTRY[_name], vehicle_gains=_gains)

#: The classical feedback laws with their tuned defaults (passive settings and paper-gain variants
#: excluded): the trainer's held-out comparison and warm-start demonstrators.
CLASSICAL: tuple[str, ...] = ("skyhook", "groundhook", "hybrid", "add", "sh-add", "sensitivity", "clipped-lqr")
