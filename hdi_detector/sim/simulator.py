"""The quadrotor simulator: vehicle dynamics, actuators, flight controller and sensors composed at a fixed rate.

One physics step (:meth:`Simulator.step`, ``physics_rate_hz``, 1 kHz default) runs its parts in this
order, each an object with its own named state, the way RotorPy separates vehicle, controller, wind and
sensors:

1. open-loop inputs of this step, drawn ahead in blocks (:class:`~hdi_detector.sim.inputs.FlightInputs`:
   the person's forces, wind and labels, setpoints, sensor errors, rotor thrust factors);
2. forces and accelerations from the current state (:class:`~hdi_detector.sim.actuators.Motors` give the
   rotor thrusts, :class:`~hdi_detector.sim.vehicle_dynamics.VehicleDynamics` the rigid body and drag; the
   actuators lag, so this step's commands do not enter here);
3. sensors at t_k (:class:`~hdi_detector.sim.sensors.Imu`, :class:`~hdi_detector.sim.sensors.MotionCapture`
   with its latency; arriving mocap samples update the controller's measurement);
4. the flight controller's motor commands (:class:`~hdi_detector.sim.controller.FlightController`);
5. the motors' dead time and speed lag (:meth:`~hdi_detector.sim.actuators.Motors.step`);
6. the logs at t_k, then the rigid body's semi-implicit Euler step
   (:meth:`~hdi_detector.sim.vehicle_dynamics.VehicleDynamics.integrate`).

What each part models, and what it leaves out, is in its module's docstring (the paper's section 3;
calibration to the real QDrone in doc/simulator.md; ``ideal_vehicle`` in the scenario switches the
airframe's imperfections off). Sensors: IMU (REP-145 specific force, +9.81 on z at rest) with noise, bias,
bias walk, broadband and rotor-frequency vibration; motion capture at 250 Hz with noise, latency and
dropouts; the motor commands as sent. Commands in flight: ``set_override`` replaces one channel's output
(MRFT), ``set_z_gains`` flies new altitude gains, ``set_hold_position`` holds the current position
(compliance); ``release_payload`` / ``attach_payload`` change the mass at that instant; ``hover_command``
is the per-motor command that holds the current weight.

The parts are written on plain floats (one flight, tens of microseconds per step in CPython) and run
unchanged on numpy arrays in :class:`BatchSimulator` (one element per flight, the
:mod:`~hdi_detector.sim.elementwise` namespace switches the math) for the dataset generator.

Determinism: every random draw comes from the ``numpy.random.Generator`` passed in (spawned into
independent IMU, mocap, wind and thrust streams), drawn in fixed-size blocks; the same scenario and seed
give identical arrays bit for bit (test/test_sim_bit_exact.py holds seeded flights to a golden file).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from hdi_detector.sim.actuators import Motors
from hdi_detector.sim.controller import CHANNEL_PITCH, CHANNEL_ROLL, CHANNEL_Z, FlightController
from hdi_detector.sim.elementwise import ArrayMath, ScalarMath
from hdi_detector.sim.flight_log import (IMU_FIELDS, LABEL_FIELDS, MOCAP_FIELDS, MOTOR_FIELDS, SETPOINT_FIELDS,
                                         TRUTH_FIELDS, FlightLog, flight_log_from_rows)
from hdi_detector.sim.inputs import FlightInputs
from hdi_detector.sim.platform import Platform, load_platform
from hdi_detector.sim.scenario import Scenario, load_scenario
from hdi_detector.sim.sensors import Imu, MotionCapture, imu_misalignment
from hdi_detector.sim.vehicle_dynamics import VehicleDynamics, VehicleState

BLOCK_STEPS = 1000


def _rates_ratio(physics_hz: float, rate_hz: float, what: str) -> int:
    ratio = physics_hz / rate_hz
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-6 * ratio:
        raise ValueError(f'{what} ({rate_hz} Hz) must divide the physics rate ({physics_hz} Hz)')
    return n


class Simulator:
    """One simulated quadrotor flight; call :meth:`step` at the physics rate (``dt_s``).

    ``platform`` and ``scenario`` accept objects, names, paths or dicts (``platform=None``: the
    scenario's). ``record`` keeps every sample for :meth:`flight_log` (run_scenario); the live node turns
    it off and reads what each step refreshes: ``imu_out`` (t, gyro xyz, accel xyz), ``motor_out``
    (t, u1..u4), ``mocap_out`` (list of (capture t, px, py, pz, qw, qx, qy, qz) arriving this step), and
    on truth-rate steps ``truth_out`` (t, p xyz, v xyz, q wxyz, w xyz), ``label_out`` (t, interaction,
    force xyz, torque xyz, wind xyz, payload_attached) and ``setpoint_out`` (t, x, y, z, yaw), else None
    (field names: ``IMU_FIELDS`` ... ``SETPOINT_FIELDS`` in :mod:`hdi_detector.sim.flight_log`).

    The parts it composes: ``vehicle_state`` (:class:`VehicleState`), ``dynamics``
    (:class:`VehicleDynamics`), ``motors`` (:class:`Motors`, their speeds), ``controller``
    (:class:`FlightController`, its measurement, integrals, overrides and hold), ``imu`` (:class:`Imu`) and
    ``mocap`` (:class:`MotionCapture`, the samples in flight). :class:`BatchSimulator` runs the very same
    step on numpy arrays, one element per flight.
    """

    _math: Any = ScalarMath
    _batch = False

    def __init__(self, platform: Platform | str | dict | None, scenario: Scenario | str | dict,
                 rng: np.random.Generator, record: bool = True) -> None:
        scenario = load_scenario(scenario)
        platform = _resolve_platform(platform, scenario)
        self._setup([platform], [scenario], [rng], record)

    # ----------------------------------------------------------------- set-up shared with the batch
    def _param(self, values: list[float]) -> Any:
        """One per-flight parameter: a float here, an array in the batch."""
        return values[0]

    def _setup(self, platforms: list[Platform], scenarios: list[Scenario], rngs: list[np.random.Generator],
               record: bool) -> None:
        p, scenario = platforms[0], scenarios[0]
        self.platform = p
        self.scenario = scenario
        self.record = record
        self.dt_s = dt = 1.0 / scenario.physics_rate_hz
        self._imu_every = _rates_ratio(scenario.physics_rate_hz, p.imu.rate_hz, 'imu.rate_hz')
        self._mocap_every = _rates_ratio(scenario.physics_rate_hz, p.mocap.rate_hz, 'mocap.rate_hz')
        self._truth_every = _rates_ratio(scenario.physics_rate_hz, scenario.truth_rate_hz, 'truth_rate_hz')
        self._mocap_latency_steps = int(round(p.mocap.latency_s / dt))
        self._inputs = [FlightInputs(pl, sc, r, dt, self._imu_every, self._mocap_every)
                        for pl, sc, r in zip(platforms, scenarios, rngs)]
        self._release_steps: dict[int, list[int]] = {}
        for i, sc in enumerate(scenarios):
            for ev in sc.events:
                if ev.type == 'release_payload':
                    self._release_steps.setdefault(int(round(ev.t_s / dt)), []).append(i)
        par: Callable[[list], Any] = self._param
        self.mass_kg = par([pl.total_mass_kg for pl in platforms])
        self.payload_attached = par([pl.payload_mass_kg > 0.0 for pl in platforms])
        self._empty_mass = par([pl.mass_kg for pl in platforms])
        self.payload_release_s: Any = par([None for _ in platforms]) if not self._batch else [None] * len(platforms)
        # The parts of the step (constants shared by a batch: checked in BatchSimulator). Trim imperfections
        # (static thrust scale, yaw trim torque, IMU mounting tilt) are per flight, off on an ideal vehicle.
        mf = self._math
        ideal = [sc.ideal_vehicle for sc in scenarios]
        wps = [sc.setpoints[0] for sc in scenarios]
        zero = par([0.0 for _ in platforms])
        pos = [par([w.position_m[i] for w in wps]) for i in range(3)]
        s0 = par([pl.hover_command(pl.total_mass_kg) if scenario.armed else 0.0 for pl in platforms])
        self.vehicle_state = VehicleState(
            position_m=(pos[0], pos[1], pos[2]), velocity_mps=(zero, zero, zero),
            q_wxyz=(par([math.cos(w.yaw_rad / 2.0) for w in wps]), zero, zero,
                    par([math.sin(w.yaw_rad / 2.0) for w in wps])),
            angular_velocity_rps=(zero, zero, zero))
        self.dynamics = VehicleDynamics(platforms, ideal, par, mf.sqrt)
        self.motors = Motors(platforms, ideal, par, dt, s0)
        self.controller = FlightController(platforms, scenario.armed, par, dt, mf, pos, zero)
        rots = [imu_misalignment((0.0, 0.0, 0.0) if ok else pl.imu.mounting_rpy_rad)
                for pl, ok in zip(platforms, ideal)]
        self.imu = Imu(tuple(par([r[i] for r in rots]) for i in range(9)))
        self.mocap = MotionCapture(self._mocap_latency_steps, mf.sqrt)
        self.k = 0
        self._blk_k0 = 0
        self._blk_n = 0
        self._mocap_j = 0
        self.imu_out: tuple = ()
        self.motor_out: tuple = ()
        self.mocap_out: list = []
        self.truth_out: tuple | None = None
        self.label_out: tuple | None = None
        self.setpoint_out: tuple | None = None
        self._rec: dict[str, list] = {name: [] for name in ('imu', 'mocap', 'motors', 'setpoint', 'truth', 'label')}

    # ----------------------------------------------------------------- runtime interface
    @property
    def t_s(self) -> float:
        """Simulated time of the next step."""
        return self.k * self.dt_s

    @property
    def hover_command(self) -> float:
        """Per-motor command at which thrust equals the current weight (drops when the payload is released)."""
        return self.platform.hover_command(self.mass_kg)

    @property
    def feedforward_command(self) -> Any:
        """The controller's hover feed-forward per motor (the start-of-flight mass; 0 unarmed)."""
        return self.controller.feedforward_command

    def release_payload(self) -> bool:
        """Drop the payload now (mass changes at this instant); False if none is attached."""
        if not self.payload_attached:
            return False
        self.payload_attached = False
        self.mass_kg = self.platform.mass_kg
        self.payload_release_s = self.t_s
        return True

    def attach_payload(self, mass_kg: float | None = None) -> bool:
        """Hang a payload (default: the profile's) on the vehicle now, e.g. after a gripper reload.

        The controller's feed-forward and command scaling stay those of the start of the flight; the
        altitude integral takes up any difference. False if one is attached already or the mass is 0.
        """
        mass = self.platform.payload_mass_kg if mass_kg is None else float(mass_kg)
        if self.payload_attached or not (0.0 < mass <= 1.0):
            return False
        self.payload_attached = True
        self.mass_kg = self.platform.mass_kg + mass
        return True

    def _scheduled_release(self, flights: list[int]) -> None:
        self.release_payload()

    def set_hold_position(self, hold: bool) -> None:
        """Compliance: while True the setpoint is the measured position and yaw at the moment it was set."""
        if hold and self.controller.hold_setpoint is None:
            self.controller.hold_position(self.vehicle_state.q_wxyz)
        elif not hold:
            self.controller.hold_position(None)

    @property
    def holding_position(self) -> bool:
        """Whether a hold-position request is in force."""
        return self.controller.hold_setpoint is not None

    def set_override(self, channel: int, active: bool, command: float = 0.0) -> None:
        """ControllerOverride: replace the z (z command units) or roll/pitch (per-motor differential) output.

        The z integral freezes while z is overridden. Raises ValueError on an unknown channel or a
        non-finite command.
        """
        self.controller.set_override(channel, active, command)

    @property
    def z_gains(self) -> tuple[float, float, float]:
        """Altitude gains flown now: (kp_z, kd_z, ki_z) in z command units per m, per m/s, per m s."""
        return self.controller.z_gains

    def set_z_gains(self, kp_z: float, kd_z: float, ki_z: float | None = None) -> None:
        """Fly these altitude PD(+I) gains from the next step on (e.g. MRFT-tuned gains handed over by sysid).

        ``ki_z`` None keeps the current integral gain. The integral state is kept (it is stored as a
        command, so a new ki_z changes only its future rate, bumplessly); a new kp_z acts on the current
        height error at once, as on a flight controller whose parameters are set in flight. Raises
        ValueError on a non-finite or negative gain.
        """
        self.controller.set_z_gains(kp_z, kd_z, ki_z)

    # ----------------------------------------------------------------- blocks of pre-drawn inputs
    def _new_block(self) -> None:
        blocks = [fi.block(self.k, BLOCK_STEPS) for fi in self._inputs]
        b = blocks[0]
        self._b_force = b['force_n'].tolist()
        self._b_torque = b['torque_nm'].tolist()
        self._b_wind = b['wind_mps'].tolist()
        self._b_label = b['label'].tolist()
        self._b_sp = b['setpoint'].tolist()
        self._b_thrust = (b['thrust'] * np.array([self.motors.static_scale])).tolist()
        self._b_climb = b['climb_noise'].tolist()
        self._b_imu = b['imu'].tolist()
        self._b_mocap = np.concatenate([b['mocap_noise'], b['mocap_valid'][:, None]], axis=1).tolist()
        self._mocap_j = 0
        self._blk_k0 = self.k
        self._blk_n = BLOCK_STEPS

    # ----------------------------------------------------------------- one physics step
    def step(self) -> None:
        """Advance by ``dt_s``: inputs, forces, sensors, controller, actuators, logs, rigid body."""
        k = self.k
        if k in self._release_steps:
            self._scheduled_release(self._release_steps[k])
        j = k - self._blk_k0
        if j >= self._blk_n:
            self._new_block()
            j = 0
        t = k * self.dt_s
        x = self.vehicle_state
        motors = self.motors
        record = self.record
        force, torque, wind = self._b_force[j], self._b_torque[j], self._b_wind[j]

        # Forces at t_k from the current state (the actuators lag, so this step's commands do not enter).
        sf, acc, dw = self.dynamics.accelerations(x, motors.thrusts_n(self._b_thrust[j]), motors.speeds,
                                                  force, torque, wind, self.mass_kg)

        # Sensors at t_k; mocap samples arriving now update the controller's measurement.
        imu = self.imu.measure(t, x.angular_velocity_rps, sf, self._b_imu[j])
        if k % self._imu_every == 0:
            self.imu_out = imu
            if record:
                self._rec['imu'].append(imu)
        if k % self._mocap_every == 0:
            sample = self.mocap.capture(k, t, x, self._b_mocap[self._mocap_j])
            self._mocap_j += 1
            if record:
                self._rec['mocap'].append(sample)
        controller = self.controller
        if k >= self.mocap.next_arrival_k:
            arrived = self.mocap.arrivals(k)
            for sample in arrived:
                controller.measure(sample)
            self.mocap_out = arrived if self._batch else [s[:8] for s in arrived if s[8]]
        elif self.mocap_out:
            self.mocap_out = []

        # Flight controller on the scenario's (or the held) setpoint, then the motors.
        hold = controller.hold_setpoint
        sp = self._b_sp[j] if hold is None else hold
        u = controller.commands(x.q_wxyz, x.velocity_mps[2], imu[1:4], sp, self._b_climb[j])
        self.motor_out = mo = (t, *u)
        if record:
            self._rec['motors'].append(mo)
        motors.step(u)

        # Truth / label / setpoint logs at t_k, then the rigid body's step to t_k+1.
        if k % self._truth_every == 0:
            self.truth_out = tr = (t, *x.position_m, *x.velocity_mps, *x.q_wxyz, *x.angular_velocity_rps)
            self.label_out = lb = (t, self._b_label[j], *force, *torque, *wind, self.payload_attached)
            self.setpoint_out = spo = (t, sp[0], sp[1], sp[2], sp[3])
            if record:
                self._rec['truth'].append(tr)
                self._rec['label'].append(lb)
                self._rec['setpoint'].append(spo)
        else:
            self.truth_out = self.label_out = self.setpoint_out = None
        self.dynamics.integrate(x, acc, dw, self.dt_s)
        self.k = k + 1

    # ----------------------------------------------------------------- state access
    def state(self) -> dict[str, Any]:
        """True state now: position_m, velocity_mps, q_wxyz, angular_velocity_rps, motor_speeds, mass_kg."""
        x = self.vehicle_state
        return {'t_s': self.t_s, 'position_m': np.array(x.position_m), 'velocity_mps': np.array(x.velocity_mps),
                'q_wxyz': np.array(x.q_wxyz), 'angular_velocity_rps': np.array(x.angular_velocity_rps),
                'motor_speeds': np.array(self.motors.speeds), 'mass_kg': self.mass_kg,
                'payload_attached': self.payload_attached}

    def run(self, duration_s: float | None = None) -> None:
        """Step until ``duration_s`` of simulated time (default: the scenario's duration)."""
        end = int(round((self.scenario.duration_s if duration_s is None else duration_s) / self.dt_s))
        step = self.step
        for _ in range(self.k, end):
            step()

    def _arrays(self, name: str, width: int) -> np.ndarray:
        """Recorded rows of ``name`` as (N, width) (scalar) or (N, width, B) (batch; time is column 0)."""
        return np.asarray(self._rec[name], dtype=float).reshape(-1, width)

    def flight_log(self, seed: int | None = None) -> FlightLog:
        """Arrays of everything recorded so far (requires ``record=True``)."""
        return self._flight_log(0, seed)

    def _flight_log(self, i: int, seed: int | None) -> FlightLog:
        if not self.record:
            raise RuntimeError('flight_log() needs record=True')
        sc = self._inputs[i].scenario
        n_end = int(round(sc.duration_s / self.dt_s))
        rows = {}
        for name, fields in (('imu', IMU_FIELDS), ('motors', MOTOR_FIELDS), ('mocap', MOCAP_FIELDS),
                             ('truth', TRUTH_FIELDS), ('setpoint', SETPOINT_FIELDS), ('label', LABEL_FIELDS)):
            a = self._arrays(name, len(fields))
            a = a[:, :, i] if a.ndim == 3 else a
            rows[name] = a[a[:, 0] < n_end * self.dt_s - 1e-9 * self.dt_s]
        return flight_log_from_rows(rows, self._mocap_latency_steps * self.dt_s,
                                    self._platforms[i] if self._batch else self.platform, sc, seed,
                                    self.payload_release_s[i] if self._batch else self.payload_release_s)


class BatchSimulator(Simulator):
    """Many flights stepped together: :meth:`Simulator.step` on numpy arrays, one element per flight.

    The flights must share everything the step treats as a constant: physics/sensor rates, dead
    times, inertia, arm, motor thrust, gains, mocap, IMU rate, armed (use one base profile; mass, payload,
    drag, the motor time constant, climb-rate damping, trims and IMU error levels may differ, as may
    scenarios, durations and seeds). Hold-position and
    overrides are single-flight features and are not offered here. Each flight's inputs are drawn
    from its own generator exactly as :class:`Simulator` draws them, so a flight equals the
    single-flight simulation up to floating-point rounding of numpy's vs math's transcendental
    functions (tested to 1e-9 m).
    """

    _math = ArrayMath
    _batch = True

    def __init__(self, platforms: list[Platform], scenarios: list[Scenario | str | dict],
                 rngs: list[np.random.Generator], record: bool = True) -> None:
        scenarios = [load_scenario(s) for s in scenarios]
        platforms = [_resolve_platform(p, s) for p, s in zip(platforms, scenarios)]
        if not (len(platforms) == len(scenarios) == len(rngs) >= 1):
            raise ValueError('BatchSimulator needs as many platforms, scenarios and rngs, at least one')
        ref, ref_s = platforms[0], scenarios[0]
        shared = ('max_thrust_per_motor_n', 'arm_length_m', 'yaw_torque_per_thrust_m', 'inertia_kgm2',
                  'rotational_drag_nm_per_radps', 'motor_dead_time_s', 'z_command_delay_s', 'controller',
                  'mocap')
        for p, s in zip(platforms, scenarios):
            for name in shared:
                if getattr(p, name) != getattr(ref, name):
                    raise ValueError(f'batched flights must share platform.{name} ({p.name} differs from {ref.name})')
            if p.imu.rate_hz != ref.imu.rate_hz:   # the IMU's error levels are per flight, its rate is not
                raise ValueError(f'batched flights must share platform.imu.rate_hz ({p.name} differs from {ref.name})')
            for name in ('physics_rate_hz', 'truth_rate_hz', 'armed'):
                if getattr(s, name) != getattr(ref_s, name):
                    raise ValueError(f'batched flights must share scenario.{name}')
        self._platforms = platforms
        self._array_cache: dict[str, np.ndarray] = {}
        self._setup(platforms, scenarios, rngs, record)
        self._duration_s = max(s.duration_s for s in scenarios)

    def _param(self, values: list[Any]) -> np.ndarray:
        return np.array(values) if values and values[0] is not None else values

    def _scheduled_release(self, flights: list[int]) -> None:
        attached = self.payload_attached.copy()   # new arrays: recorded rows keep their values
        mass = self.mass_kg.copy()
        for i in flights:
            if attached[i]:
                attached[i] = False
                mass[i] = self._empty_mass[i]
                self.payload_release_s[i] = self.t_s
        self.payload_attached, self.mass_kg = attached, mass

    def release_payload(self) -> bool:
        """Not offered for a batch (releases come from the scenarios)."""
        raise NotImplementedError('BatchSimulator releases payloads from the scenarios only')

    def attach_payload(self, mass_kg: float | None = None) -> bool:
        """Not offered for a batch."""
        raise NotImplementedError('BatchSimulator attaches payloads from the platforms only')

    def set_hold_position(self, hold: bool) -> None:
        """Not offered for a batch."""
        raise NotImplementedError('hold-position is a single-flight (live) feature')

    def set_override(self, channel: int, active: bool, command: float = 0.0) -> None:
        """Not offered for a batch."""
        raise NotImplementedError('overrides are a single-flight (live) feature')

    def _new_block(self) -> None:
        blocks = [fi.block(self.k, BLOCK_STEPS) for fi in self._inputs]

        def stack(name: str) -> list:
            return list(np.stack([b[name] for b in blocks], axis=-1))   # per step: (..., B)

        self._b_force = stack('force_n')
        self._b_torque = stack('torque_nm')
        self._b_wind = stack('wind_mps')
        self._b_label = stack('label')
        self._b_sp = stack('setpoint')
        scale = np.array(self.motors.static_scale)[None]
        self._b_thrust = list(np.stack([b['thrust'] for b in blocks], axis=-1) * scale)
        self._b_climb = list(np.stack([b['climb_noise'] for b in blocks], axis=-1))
        self._b_imu = stack('imu')
        self._b_mocap = list(np.stack([np.concatenate([b['mocap_noise'], b['mocap_valid'][:, None]], axis=1)
                                       for b in blocks], axis=-1))
        self._mocap_j = 0
        self._blk_k0 = self.k
        self._blk_n = BLOCK_STEPS

    def run(self, duration_s: float | None = None) -> None:
        """Step until the longest flight's duration (or ``duration_s``)."""
        super().run(self._duration_s if duration_s is None else duration_s)

    def _arrays(self, name: str, width: int) -> np.ndarray:
        cached = self._array_cache.get(name)
        if cached is not None and cached.shape[0] == len(self._rec[name]):
            return cached
        rows = self._rec[name]
        n, b = len(rows), len(self._inputs)
        out = np.empty((n, width, b))
        if n:
            out[:, 0, :] = np.array([r[0] for r in rows])[:, None]
            for c in range(1, width):   # column-wise: one np.stack per field, not one conversion per row
                col = [r[c] for r in rows]
                try:
                    out[:, c, :] = np.stack(col)
                except ValueError:          # a field that was a plain number on some steps
                    out[:, c, :] = np.stack([np.broadcast_to(v, (b,)) for v in col])
        self._array_cache[name] = out
        return out

    def flight_logs(self, seeds: list[int | None] | None = None) -> list[FlightLog]:
        """One FlightLog per flight, each cut to its own scenario's duration."""
        seeds = seeds or [None] * len(self._inputs)
        return [self._flight_log(i, seeds[i]) for i in range(len(self._inputs))]


def _resolve_platform(platform: Platform | str | dict | None, scenario: Scenario) -> Platform:
    """The platform object for ``scenario`` (its own when None), with the scenario's payload override and checks."""
    platform = load_platform(scenario.platform if platform is None else platform)
    if scenario.payload_mass_kg is not None:
        platform = replace(platform, payload_mass_kg=scenario.payload_mass_kg)
    if any(ev.type == 'release_payload' for ev in scenario.events) and platform.payload_mass_kg <= 0.0:
        raise ValueError(f'scenario {scenario.name!r} releases a payload but platform {platform.name!r} '
                         'carries none (set payload_mass_kg)')
    return platform


def run_scenario(scenario: Scenario | str | dict, seed: int = 0, platform: Platform | str | dict | None = None
                 ) -> FlightLog:
    """Simulate a whole scenario with ``numpy.random.default_rng(seed)``; same inputs -> identical arrays."""
    sim = Simulator(platform, scenario, np.random.default_rng(seed))
    sim.run()
    return sim.flight_log(seed=seed)


__all__ = ['BatchSimulator', 'CHANNEL_PITCH', 'CHANNEL_ROLL', 'CHANNEL_Z', 'FlightLog', 'Simulator', 'run_scenario']
