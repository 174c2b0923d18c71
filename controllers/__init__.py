"""Semi-active suspension controllers for ``MRQuarterCar-v0``, with Stable-Baselines3's policy API.

Every controller is built from an env, ``Law(env, *, gains...)``, reads the env's public
description once (``env.unwrapped``: observation names, control period, damper model, nominal
params) and answers ``predict(observation, state=None, episode_start=None, deterministic=True)``
with the damper current [A], so ``stable_baselines3.common.evaluation.evaluate_policy`` runs it
unchanged. See ``controllers.base`` for the contract.

Laws: ``PassiveController`` (constant current), ``SkyhookController`` (eq. 28),
``SensitivityController`` (the paper's eqs. 4-15), and beyond the paper ``GroundhookController``,
``HybridController``, ``ADDController``, ``SHADDController``, ``ClippedLQRController``; on the
half and full car every one of them at each corner, ``ModalSkyhookController`` (sky-dampers
on the body's modes) and ``VehicleLQRController`` (the whole vehicle's clipped LQR).
``sensitivity_closed_loop_jacobian`` checks the stability claim of eq. (27). With the road ahead
(a preview observation): ``PreviewLQRController`` (the clipped LQR with the LQ-optimal road
feedforward; ``VehiclePreviewLQRController`` on a vehicle, with the rear wheels' road from the
front's) and ``MPCController`` (receding horizon on the env's own model; the ``optimal``
extra). ``SB3AgentPolicy`` wraps a trained Stable-Baselines3 agent (``agents/``) in the same API;
``registry`` names them all.
"""

from __future__ import annotations

from controllers.add import ADDController
from controllers.base import Controller, EnvDescription, check_gain, describe_env
from controllers.groundhook import DEFAULT_GROUNDHOOK_C_GND, GroundhookController
from controllers.hybrid import DEFAULT_HYBRID_ALPHA, DEFAULT_HYBRID_GAIN, HybridController
from controllers.lqr import DEFAULT_LQR_WEIGHTS, ClippedLQRController, LQRDesign, lqr_design
from controllers.modal_skyhook import DEFAULT_MODAL_ZETA, ModalSkyhookController
from controllers.mpc import MPCController
from controllers.open_loop import OpenLoopPolicy
from controllers.preview_lqr import PreviewLQRController
from controllers.passive import DEFAULT_PASSIVE_CURRENT, PassiveController
from controllers.sensitivity import (
    DEFAULT_SENSITIVITY_LEAK,
    DEFAULT_SENSITIVITY_MU1,
    DEFAULT_SENSITIVITY_MU2,
    PAPER_SENSITIVITY_MU1,
    PAPER_SENSITIVITY_MU2,
    ClosedLoopLinearisation,
    SensitivityController,
    sensitivity_closed_loop_jacobian,
    sensitivity_closed_loop_rhs,
    sensitivity_equilibrium,
    sensitivity_step,
)
from controllers.sh_add import DEFAULT_SH_ADD_ALPHA, SHADDController
from controllers.skyhook import DEFAULT_SKYHOOK_C_SKY, PAPER_SKYHOOK_C_SKY, SkyhookController
from controllers.vehicle_lqr import DEFAULT_VEHICLE_LQR_WEIGHTS, VehicleLQRController, VehiclePreviewLQRController

__all__ = [
    "Controller", "EnvDescription", "describe_env", "check_gain",
    "PassiveController", "SkyhookController", "SensitivityController",
    "GroundhookController", "HybridController", "ADDController", "SHADDController",
    "ClippedLQRController", "LQRDesign", "lqr_design", "OpenLoopPolicy", "PreviewLQRController",
    "MPCController", "ModalSkyhookController", "DEFAULT_MODAL_ZETA",
    "VehicleLQRController", "VehiclePreviewLQRController", "DEFAULT_VEHICLE_LQR_WEIGHTS",
    "sensitivity_step", "sensitivity_closed_loop_rhs", "sensitivity_equilibrium",
    "sensitivity_closed_loop_jacobian", "ClosedLoopLinearisation",
    "DEFAULT_PASSIVE_CURRENT", "PAPER_SKYHOOK_C_SKY", "DEFAULT_SKYHOOK_C_SKY",
    "PAPER_SENSITIVITY_MU1", "PAPER_SENSITIVITY_MU2", "DEFAULT_SENSITIVITY_MU1",
    "DEFAULT_SENSITIVITY_MU2", "DEFAULT_SENSITIVITY_LEAK", "DEFAULT_GROUNDHOOK_C_GND",
    "DEFAULT_HYBRID_GAIN", "DEFAULT_HYBRID_ALPHA", "DEFAULT_SH_ADD_ALPHA", "DEFAULT_LQR_WEIGHTS",
]

#: Every feedback law's class, by name (the laws that see the road ahead: ``registry``).
CONTROLLERS = {cls.__name__: cls for cls in (
    PassiveController, SkyhookController, SensitivityController, GroundhookController,
    HybridController, ADDController, SHADDController, ClippedLQRController)}
__all__.append("CONTROLLERS")
from controllers import registry  # noqa: E402  (the named controllers: controllers.registry.get(name))

# Trained agents as policies of the same API: a linear agent (``mr-train-ars``) needs numpy only;
# an SB3 agent imports stable-baselines3 when it is loaded (the "rl" extra). ``load_agent`` opens
# either kind of folder.
from controllers.agents import LinearAgentPolicy, SB3AgentPolicy, load_agent  # noqa: E402, F401  (in __all__)

__all__ += ["SB3AgentPolicy", "LinearAgentPolicy", "load_agent"]
