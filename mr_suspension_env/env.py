"""MRQuarterCarEnv: a quarter car with an MR damper whose coil current is the action."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from .render import render_frame
from .roads import Road, make_road
from .actions import action_bounds, action_to_command, check_command
from .simulation import Simulation, SuspensionTask, TaskDescription, make_task
from .step import INFO_SIGNALS, NON_FINITE_REWARD, REWARD_TERM_KEYS, reset_info, single_info, step_batch

__all__ = ["MRQuarterCarEnv", "observation_space_for", "action_space_for", "INFO_SIGNALS", "ENV_ID",
           "NON_FINITE_REWARD", "REWARD_TERM_KEYS"]

ENV_ID = "MRQuarterCar-v0"


def observation_space_for(task: SuspensionTask) -> spaces.Box:
    """float32 Box of the task's observation: the current in [0, max_current] A (unless it is
    observed with noise), the rest unbounded."""
    k = len(task.observation_names)
    low = np.full(k, -np.inf, dtype=np.float32)
    high = np.full(k, np.inf, dtype=np.float32)
    for q, (name, noise) in enumerate(zip(task.observation_names, task.observation_noise)):
        if name == "current" and noise == 0.0:
            low[q], high[q] = 0.0, task.max_current
    return spaces.Box(low, high, dtype=np.float32)


def action_space_for(task: SuspensionTask) -> spaces.Box:
    """float32 Box (1,) of the single env's action: the current [A] or the force [N]."""
    low, high = action_bounds(task)
    return spaces.Box(low, high, (1,), np.float32)


class MRQuarterCarEnv(TaskDescription, gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """A quarter-car suspension with a magneto-rheological damper, driven over a road.

    ## Description

    The two-mass quarter car of eqs. (1)-(2) of the paper (body m_s on spring k_s and MR damper,
    wheel m_u on tire k_t), with the MR damper force of eq. (3) (a sixth-order polynomial in the
    deflection rate, affine in the coil current). The agent chooses the damper current; the road
    (ISO 8608 class C at 20 m/s by default, a new realisation every episode) excites the car.
    The equations are integrated with fixed-step RK4 at ``sim_dt`` (1 ms) inside a control period
    ``control_dt`` (5 ms) over which the current is held. Coordinates are from static equilibrium.

    ## Action Space

    ``Box(0, I_max, (1,), float32)``: the commanded coil current [A], I_max = 3 A. Values outside
    are clipped to the box and counted (``info["action_clipped"]``, ``info["clipped_actions"]``);
    any real dtype is taken (float16 to float64, integers); NaN, inf or an action of another
    shape raise ``ValueError``, a complex, boolean or non-numeric one ``TypeError``. With a damper ``time_constant``
    the applied current follows the command with a first-order lag.
    ``action="force"``: ``Box(-max_force, max_force, (1,), float32)``, the desired damper force
    [N] (``max_force`` 4000 N by default), realised as the current whose force at the deflection
    rate of the control instant is nearest (the damper's exact inverse); a force the damper cannot
    give there (outside [F(v, 0 A), F(v, I_max)]) counts as clipped. ``force_tolerance`` [N] > 0
    picks the least current whose force is within it of the nearest one (near v = 0 many
    currents give nearly the same force; the exact inverse may then command up to I_max).

    ## Observation Space

    A float32 vector of named entries, in the order of ``env.unwrapped.observation_names``.
    Default: ``deflection`` z_s - z_u [m], ``deflection_rate`` z_s' - z_u' [m/s], ``body_vel``
    z_s' [m/s], ``body_acc`` z_s'' [m/s^2], ``wheel_vel`` z_u' [m/s], ``current`` applied [A].
    The ``observation`` argument picks any of: body_pos, body_vel, wheel_pos, wheel_vel,
    current, deflection, deflection_rate, body_acc, wheel_acc, tire_force (dynamic tire load [N],
    + = more compression), road_height, road_velocity, damper_force [N], tire_deflection
    z_u - z_r [m]; and the groups:

    - ``wk_state``: the eight states of the ISO 2631-1 Wk filter the env runs on z_s'' at the
      physics rate (``wk_state_0`` .. ``wk_state_7``): with them the ``comfort_wk`` reward is
      a function of the observation and the action (Markov);
    - ``road_preview`` / ``road_velocity_preview``: the road height [m] / velocity [m/s] the car
      will meet at ``preview_points`` instants equally spaced up to ``preview_time`` ahead
      (``road_preview_1`` .. ; times in ``env.unwrapped.preview_offsets``), what a preview sensor
      (camera, lidar) gives: exactly the road samples the car meets later.

    ``observation_noise`` adds sensor noise: {name: std} in the signal's unit (a group's std
    applies to all its entries) or one std per name or per entry; each entry gets std times a
    unit-variance deviate (a sum of four uniforms: bell-shaped, within +-3.5 std), from a stream
    keyed by the state of ``self.np_random`` at reset (no draw is taken: the roads are those of
    the noiseless env, and a seed repeats the noise). Bounds: the current in [0, I_max]
    (unbounded when noisy); all others unbounded.

    ## Rewards

    Minus a weighted sum of cost terms, each averaged over the physics steps of the control
    period: ``comfort`` (z_s'')^2 [m^2/s^4]; ``road_holding`` (tire_force / static load)^2;
    ``working_space`` (deflection / stroke)^2; ``effort`` (current / I_max)^2; ``comfort_wk``
    a_w^2 [m^2/s^4], z_s'' through the Wk filter (the quantity of the episode's a_w).
    Weights (``reward_weights``) default to comfort_wk 1, road_holding 1, working_space 1,
    effort 0.01, comfort 0: the return then ranks the classical laws as the benchmark's a_w does. ``info["reward_<term>"]`` holds each weighted term with its sign;
    they add up to the reward exactly.

    ## Starting State

    At rest in static equilibrium on the road's starting height (z_s = z_u = z_r(0), velocities
    0), current 0 A. Randomness enters only through the road, drawn from ``self.np_random``.

    ## Episode End

    Truncation after ``duration`` seconds (10 s: 2000 steps at 5 ms), by the env itself
    (``env.unwrapped.max_steps`` steps): the registration has no TimeLimit, so
    ``gym.make(..., duration=30.0)``, a spec round trip and rl_zoo3's ``--env-kwargs`` give
    30 s episodes, and ``env.spec.max_episode_steps`` is None (a value there would make
    ``gym.make(spec, duration=...)`` add a TimeLimit of the old length). Termination only if the
    state, or the reward (an overflowing weight), becomes non-finite
    (``info["non_finite_state"]``); non-finite observation entries
    are then returned as 0, the reward is ``NON_FINITE_REWARD`` (-1e6), reported as the term
    ``info["reward_non_finite"]`` with the other terms 0.

    ## Arguments

    All keyword-only; unknown names raise ``TypeError``, invalid values ``ValueError``.

    - ``params``: ``QuarterCarParams`` (Table 1; tire damping, stroke, bump stops, lift-off).
    - ``damper``: a ``Damper`` (``PolynomialMRDamper()`` by default; ``LinearDamper(c)``).
    - ``road``: a ``Road`` or a name such as ``"iso-C"`` or ``"iso-D-72"`` (72 km/h).
    - ``sim_dt`` [s], ``control_dt`` [s] (a whole multiple of sim_dt), ``duration`` [s].
    - ``observation``: a sequence of signal and group names.
    - ``preview_time`` [s] (0.5), ``preview_points`` (10): the preview, with a preview group
      observed (the points a whole number of sim_dt apart).
    - ``observation_noise``: sensor noise std per observed name or entry.
    - ``action``: ``"current"`` (default) or ``"force"``; ``max_force`` [N] and
      ``force_tolerance`` [N] (default 0) with the latter.
    - ``reward_weights``: a mapping of cost term to weight (missing terms take the defaults).
    - ``render_mode``: ``None`` or ``"rgb_array"`` (a drawing of the car on the road); there is no
      native window: ``gym.make(..., render_mode="human")`` shows the frames through Gymnasium's
      ``HumanRendering`` wrapper (pygame).

    Refused at construction, naming the argument: a ``sim_dt`` outside RK4's stability region or
    at which the ISO 2631-1 Wk filter cannot run at the physics rate (from 0.04 s, or below about
    1e-8 s), a noise std above 1e30, a size that cannot fit in memory (``AllocationRefused``); a
    road with content above the Nyquist rate 1 / sim_dt of the half-step grid warns.

    Every step's info: ``body_acc`` [m/s^2], ``deflection`` [m], ``tire_force`` [N] (dynamic),
    ``current`` [A] (applied), ``road_height`` [m], the ``reward_<term>`` values, ``time`` [s],
    ``action_clipped``, ``clipped_actions``; the final step adds ``episode_metrics``.

    ## Version History

    - v0: initial release. Second pass (same id, no behaviour a v0 user relied on removed):
      ISO 8608 roads by shaping filter, generated as the episode runs (``method="harmonic"``
      keeps the harmonic superposition); episode metrics at the physics rate; the env
      truncates itself at ``duration`` (no registered TimeLimit); ``render_fps`` is the control
      rate; ``sim_dt`` outside RK4's stability region is refused. The ``comfort_wk``
      term (a_w^2) and the ``wk_state`` observation; the default reward is now Wk-weighted
      (comfort_wk 1, road_holding 1, working_space 1, effort 0.01; the unweighted comfort
      term, 1 before, is 0: pass ``reward_weights`` for the old reward); road preview,
      observation noise and the force action as options. Hardening (no result of a valid task
      changes): a non-finite reward terminates as a non-finite state does; complex, boolean and
      non-numeric actions raise ``TypeError`` (before: ``ValueError``, or a silent cast of a
      complex action); ``reset(options=...)`` must be a mapping; a ``sim_dt`` at which the Wk
      filter is unstable (>= 0.04 s) or loses its gain (< about 1e-8 s) is refused (before: an
      a_w of inf or NaN); aliased roads warn; sizes that cannot fit are refused up front.
      The force action's ``force_tolerance`` option (default 0: results unchanged).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 200}

    def __init__(self, *, render_mode: str | None = None, **task: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got "
                             f"{render_mode!r}; the env draws frames only (there is no native 'human' window): "
                             "gym.make(..., render_mode='human') shows them through Gymnasium's HumanRendering "
                             "wrapper (needs pygame)")
        if "road" in task and task["road"] is not None and not isinstance(task["road"], (Road, str)):
            raise TypeError(f"road must be a Road or a road name, got {task['road']!r}")
        self.task = make_task(**task)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.task.control_dt}
        self.action_space = action_space_for(self.task)
        self.observation_space = observation_space_for(self.task)
        self._sim = Simulation(self.task, 1)
        self._force_action = self.task.action == "force"
        self._max_current = self.task.max_current
        self._clipped = 0
        self._needs_reset = True

    @property
    def max_steps(self) -> int:
        """Steps per episode (duration / control_dt)."""
        return self.task.n_steps

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start an episode on a new road realisation. ``options={"road": Road or name}`` drives
        this episode on another road profile; other option keys raise ``ValueError``."""
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"options must be a mapping (e.g. {{'road': 'iso-D'}}) or None, got {options!r}")
        super().reset(seed=seed)
        road = None
        if options:
            unknown = sorted(set(options) - {"road"})
            if unknown:
                raise ValueError(f"unknown reset option(s) {unknown}; known: ['road']")
            road = make_road(options["road"])
        self._sim.reset_car(0, self.np_random, road)
        self._clipped = 0
        self._needs_reset = False
        info: dict[str, Any] = {name: float(values[0]) for name, values in reset_info(self._sim).items()}
        return self._sim.observation()[0], info

    def step(self, action: NDArray[np.float32]) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """Hold the damper current ``action`` [A] (shape (1,)) for one control period."""
        if self._needs_reset:
            raise RuntimeError("the episode is over (or never started): call reset() first")
        sim = self._sim
        if self._force_action:
            command, clipped = action_to_command(self.task, action, sim.cars.signals)
        else:  # the fast path of the default action
            command, clipped = check_command(action, self._max_current)
        self._clipped += clipped
        sim.cars.command[0] = command
        observation, ended = sim.advance()
        batch = step_batch(sim, observation, ended)
        info = single_info(batch, clipped, self._clipped)
        if ended:
            self._needs_reset = True
        return (batch.observation[0], float(batch.rewards[0]), bool(batch.terminated[0]),
                bool(batch.truncated[0]), info)

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode != "rgb_array":
            return None
        return render_frame(self._sim.cars.signals[:, 0], self.task.params.stroke)
