"""Platform profiles: airframe, actuators, flight-controller gains and sensors of one multirotor.

A profile is a YAML file (``hdi_detector/sim/profiles/<name>.yaml``); a user adds an airframe by
dropping a file there or by passing a path to :func:`load_platform`. Units are in the field names
and stated in the shipped profiles.

The z channel (collective) seen by the altitude controller, linearised at hover, is
``K_eq exp(-tau s) / (s (T1 s + 1) (T_prop s + 1))`` (the paper's eq 11) with

- ``K_eq = z_command_thrust_n / alpha_z``  [m/s per unit z command]
  (steady climb rate per unit of z command; ``K_eq / T1`` is the initial acceleration),
- ``T1 = (total mass - z_velocity_damping_n_per_mps (motor_dead_time_s + motor_time_constant_s)) / alpha_z``
  [s] (the onboard damping acts through the motors' lag, which takes a little off the apparent mass), where
  ``alpha_z = z_velocity_damping_n_per_mps + drag_linear_n_per_mps.z`` is the total vertical damping:
  mostly the onboard flight controller's vertical-velocity damping (on the ground-relative climb rate,
  acting through the motor commands), plus the small aerodynamic rotor drag (on the air-relative
  velocity, so the only part a vertical gust pushes through),
- ``T_prop = motor_time_constant_s``  [s],
- ``tau = motor_dead_time_s + z_command_delay_s`` (+ ``mocap.latency_s`` when the output is the
  motion-capture measurement rather than the true height) [s].

:func:`z_channel_linearisation` computes these; the test suite checks them against the paper's
Table 2 and against a simulated step response.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from hdi_detector.geometry import GRAVITY_MPS2  # 9.81, the model gravity (see geometry)
from hdi_detector.sim.config import ConfigError, build, read_mapping, require

PROFILE_DIR = Path(__file__).resolve().parent / 'profiles'

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the simulated flight controller (PD attitude/altitude, PID horizontal, PD yaw).

    Units: z command units per m (kp_z), per m/s (kd_z), per m s (ki_z); tilt angles via desired
    horizontal acceleration: kp_xy [1/s^2], kd_xy [1/s], ki_xy [1/s^3]; attitude/yaw outputs are
    per-motor normalised command differentials: kp_att [1/rad], kd_att [s/rad].
    """

    kp_z: float = 40.0
    kd_z: float = 18.0
    ki_z: float = 8.0
    z_integral_limit: float = 10.0        # |ki_z * integral| limit [z command units]
    kp_xy: float = 4.0
    kd_xy: float = 3.2
    ki_xy: float = 1.0
    xy_integral_limit_mps2: float = 3.0   # |ki_xy * integral| limit [m/s^2]
    max_tilt_rad: float = 0.35
    kp_att: float = 0.30
    kd_att: float = 0.045
    kp_yaw: float = 0.4
    kd_yaw: float = 0.15
    max_yaw_command: float = 0.30        # |yaw differential| limit [normalised motor command]
    velocity_filter_hz: float = 20.0      # low-pass of the mocap-differenced velocity used by the D terms
    tilt_compensation: bool = True        # collective / sqrt(cos(roll) cos(pitch))

    def validate(self, where: str) -> None:
        """Reject negative gains and non-physical limits."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, bool):
                require(value >= 0.0, f'{where}.{f.name}', f'must be >= 0, got {value}')
        require(0.0 < self.max_tilt_rad < 1.2, f'{where}.max_tilt_rad', 'must be in (0, 1.2) rad')
        require(self.velocity_filter_hz > 0.0, f'{where}.velocity_filter_hz', 'must be > 0')


@dataclass(frozen=True)
class ImuParams:
    """IMU error model (BMI160-like defaults). Noise densities are continuous-time (per sqrt(Hz))."""

    rate_hz: float = 1000.0
    gyro_noise_density_rps_per_sqrt_hz: float = 1.2e-4     # BMI160: 0.007 deg/s/sqrt(Hz)
    accel_noise_density_mps2_per_sqrt_hz: float = 1.8e-3   # BMI160: 180 ug/sqrt(Hz)
    gyro_bias_std_rps: float = 0.005                       # initial (turn-on) bias, per axis
    accel_bias_std_mps2: float = 0.03
    gyro_bias_walk_rps_per_sqrt_s: float = 2.0e-5          # bias random walk
    accel_bias_walk_mps2_per_sqrt_s: float = 2.0e-4
    gyro_vibration_std_rps: float = 0.01                   # broadband part of motor vibration while armed, x y
    gyro_z_vibration_std_rps: float | None = None          # ... gyro z (None: as x and y)
    accel_vibration_std_mps2: float = 0.15                 # ... accelerometer x and y
    accel_z_vibration_std_mps2: float | None = None        # ... accelerometer z (None: as x and y)
    vibration_corner_hz: float | None = None               # broadband part: None white, else first-order low-pass
    # Narrow-band part at the rotors' frequency (the main vibration of a real airframe), rms per axis.
    vibration_frequency_hz: float = 190.0
    vibration_bandwidth_hz: float = 15.0
    accel_tone_std_mps2: Vec3 = (0.0, 0.0, 0.0)
    gyro_tone_std_rps: Vec3 = (0.0, 0.0, 0.0)
    # The IMU board's mounting misalignment (ZYX roll, pitch, yaw of its axes in the body frame): the
    # attitude estimated from it is tilted by as much, which a real hover's tilt_norm shows.
    mounting_rpy_rad: Vec3 = (0.0, 0.0, 0.0)

    def variances(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Per-axis variance of one sample's error while armed, (gyro [rad^2/s^2], accel [m^2/s^4]): white
        noise, broadband and rotor-tone vibration (biases excluded), for the Imu message's covariances."""
        g_xy, a_xy = self.gyro_vibration_std_rps, self.accel_vibration_std_mps2
        gz = g_xy if self.gyro_z_vibration_std_rps is None else self.gyro_z_vibration_std_rps
        az = a_xy if self.accel_z_vibration_std_mps2 is None else self.accel_z_vibration_std_mps2
        wg = self.gyro_noise_density_rps_per_sqrt_hz ** 2 * self.rate_hz
        wa = self.accel_noise_density_mps2_per_sqrt_hz ** 2 * self.rate_hz
        g = tuple(wg + v ** 2 + t ** 2 for v, t in zip((g_xy, g_xy, gz), self.gyro_tone_std_rps))
        a = tuple(wa + v ** 2 + t ** 2 for v, t in zip((a_xy, a_xy, az), self.accel_tone_std_mps2))
        return g, a

    def validate(self, where: str) -> None:
        """Rates positive, noise levels non-negative."""
        require(self.rate_hz > 0.0, f'{where}.rate_hz', 'must be > 0')
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == 'mounting_rpy_rad':
                require(all(abs(x) <= 0.2 for x in v), f'{where}.{f.name}', 'each must be in [-0.2, 0.2] rad')
                continue
            for x in (v if isinstance(v, tuple) else () if v is None else (v,)):
                require(x >= 0.0, f'{where}.{f.name}', 'must be >= 0')
        require(0.0 < self.vibration_frequency_hz < 0.5 * self.rate_hz, f'{where}.vibration_frequency_hz',
                'must be in (0, rate_hz / 2)')
        require(self.vibration_bandwidth_hz > 0.0, f'{where}.vibration_bandwidth_hz', 'must be > 0')


@dataclass(frozen=True)
class MocapParams:
    """Motion-capture (OptiTrack-like) pose: noise, latency, dropouts."""

    rate_hz: float = 250.0
    position_noise_std_m: float = 0.0003
    attitude_noise_std_rad: float = 0.002
    latency_s: float = 0.002
    dropout_rate_hz: float = 0.0          # mean dropout starts per second (Poisson)
    dropout_duration_s: float = 0.05

    def validate(self, where: str) -> None:
        """Rates positive, others non-negative."""
        require(self.rate_hz > 0.0, f'{where}.rate_hz', 'must be > 0')
        for f in dataclasses.fields(self):
            require(getattr(self, f.name) >= 0.0, f'{where}.{f.name}', 'must be >= 0')


@dataclass(frozen=True)
class Table2:
    """Reference z-channel identification (the paper's Table 2) this profile was chosen to reproduce."""

    k_eq: float
    t_prop_s: float
    t1_s: float
    tau_s: float


@dataclass(frozen=True)
class Platform:
    """One multirotor: rigid body (eqs 5 to 8), X-quad mixing (eq 4), FOPDT actuators (eq 9), drag, gains, sensors.

    ``mass_kg`` is the airframe without the detachable payload (gripper included where fitted);
    ``payload_mass_kg`` hangs on it at the start of a flight until released.
    """

    name: str
    mass_kg: float
    inertia_kgm2: Vec3
    arm_length_m: float                  # centre to motor (motors on the diagonals of an X frame)
    max_thrust_per_motor_n: float        # thrust at command 1.0; thrust = max * speed^2 (eq 1)
    yaw_torque_per_thrust_m: float       # k_tau / k_f (eq 3)
    motor_time_constant_s: float         # T_prop (eq 9)
    motor_dead_time_s: float             # ESC + motor dead time of every motor (part of tau in eq 9)
    z_command_delay_s: float             # extra transport delay of the collective (altitude) command
    z_command_thrust_n: float            # collective thrust per unit z command, at the nominal hover [N]
    drag_linear_n_per_mps: Vec3          # alpha (eq 6), body FLU axes, aerodynamic rotor drag on the
    #                                      air-relative velocity, at the nominal hover rotor speed (scales with
    #                                      the mean rotor speed)
    drag_quadratic_n_per_m2ps2: Vec3     # quadratic part of alpha, body axes
    rotational_drag_nm_per_radps: Vec3   # lambda (eq 7)
    payload_mass_kg: float = 0.0
    # Onboard vertical-velocity damping of the flight controller [N of collective thrust per m/s of the
    # ground-relative climb rate]: with drag_linear z it makes Table 2's T1 (see z_channel_linearisation).
    z_velocity_damping_n_per_mps: float = 0.0
    # Trim imperfections of a real airframe (issue 15): a constant yaw torque (motor tilt, CW/CCW propeller
    # differences) that the yaw PD balances with a constant CW/CCW command split and yaw error; a static
    # per-motor thrust scale (MotorCommands numbering); and each rotor's thrust fluctuation (relative std,
    # low-passed with its time constant), which shakes the hovering vehicle at low frequency.
    yaw_trim_torque_nm: float = 0.0
    motor_thrust_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    thrust_noise_std: float = 0.0
    thrust_noise_time_constant_s: float = 0.05
    # Noise of the onboard climb-rate estimate the inner damping loop acts on (low-passed, m/s): the real
    # hover's collective motor-command jitter at 1 to 20 Hz (CW and CCW move together).
    climb_rate_noise_std_mps: float = 0.0
    climb_rate_noise_time_constant_s: float = 0.03
    # Battery sag: every rotor's thrust at a given command falls by this fraction per second of flight
    # (to at most 25 %); the altitude integral raises the commands, as the real hover's 3-5 % in 30 s.
    battery_sag_per_s: float = 0.0
    controller: ControllerGains = field(default_factory=ControllerGains)
    imu: ImuParams = field(default_factory=ImuParams)
    mocap: MocapParams = field(default_factory=MocapParams)
    table2: Table2 | None = None
    description: str = ''

    def validate(self, where: str) -> None:
        """Physical sanity: positive mass/inertia/time constants, enough thrust to hover with the payload."""
        for name in ('mass_kg', 'arm_length_m', 'max_thrust_per_motor_n', 'motor_time_constant_s',
                     'z_command_thrust_n'):
            require(getattr(self, name) > 0.0, f'{where}.{name}', f'must be > 0, got {getattr(self, name)}')
        for name in ('motor_dead_time_s', 'z_command_delay_s', 'payload_mass_kg', 'yaw_torque_per_thrust_m',
                     'z_velocity_damping_n_per_mps'):
            require(getattr(self, name) >= 0.0, f'{where}.{name}', f'must be >= 0, got {getattr(self, name)}')
        for name in ('inertia_kgm2',):
            require(all(v > 0.0 for v in getattr(self, name)), f'{where}.{name}', 'all values must be > 0')
        for name in ('drag_linear_n_per_mps', 'drag_quadratic_n_per_m2ps2', 'rotational_drag_nm_per_radps'):
            require(all(v >= 0.0 for v in getattr(self, name)), f'{where}.{name}', 'all values must be >= 0')
        require(self.vertical_damping_n_per_mps > 0.0, f'{where}.z_velocity_damping_n_per_mps',
                'with drag_linear_n_per_mps z it must be > 0 (their sum sets T1 of the z channel)')
        require(all(0.5 <= k <= 1.5 for k in self.motor_thrust_scale), f'{where}.motor_thrust_scale',
                'each must be in [0.5, 1.5]')
        require(0.0 <= self.thrust_noise_std <= 0.3, f'{where}.thrust_noise_std', 'must be in [0, 0.3]')
        require(self.thrust_noise_time_constant_s > 0.0, f'{where}.thrust_noise_time_constant_s', 'must be > 0')
        require(0.0 <= self.battery_sag_per_s <= 0.02, f'{where}.battery_sag_per_s', 'must be in [0, 0.02] per s')
        require(0.0 <= self.climb_rate_noise_std_mps <= 1.0, f'{where}.climb_rate_noise_std_mps', 'must be in [0, 1]')
        require(self.climb_rate_noise_time_constant_s > 0.0, f'{where}.climb_rate_noise_time_constant_s',
                'must be > 0')
        require(abs(self.yaw_trim_torque_nm) <= 0.2, f'{where}.yaw_trim_torque_nm', 'must be in [-0.2, 0.2] N m')
        hover = self.hover_command(self.total_mass_kg)
        require(hover < 0.9, f'{where}.max_thrust_per_motor_n',
                f'hover with the payload needs command {hover:.2f} (>= 0.9): not enough thrust')

    @property
    def total_mass_kg(self) -> float:
        """Airframe plus the payload attached at the start."""
        return self.mass_kg + self.payload_mass_kg

    def hover_command(self, mass_kg: float) -> float:
        """Per-motor normalised command at which four motors hold ``mass_kg`` (thrust = max * u^2)."""
        return math.sqrt(mass_kg * GRAVITY_MPS2 / (4.0 * self.max_thrust_per_motor_n))

    @property
    def vertical_damping_n_per_mps(self) -> float:
        """alpha_z of the linearised z channel: onboard velocity damping + aerodynamic vertical drag at hover."""
        return self.z_velocity_damping_n_per_mps + self.drag_linear_n_per_mps[2]

    @property
    def z_command_to_motor(self) -> float:
        """Per-motor command change per unit z command (fixed by the nominal hover point)."""
        u_h = self.hover_command(self.total_mass_kg)
        return self.z_command_thrust_n / (8.0 * self.max_thrust_per_motor_n * u_h)


@dataclass(frozen=True)
class ZChannelModel:
    """z channel linearised at hover, eq 11: K_eq exp(-tau s) / (s (T1 s + 1) (T_prop s + 1))."""

    k_eq: float          # [m/s per unit z command]
    t_prop_s: float
    t1_s: float
    tau_s: float         # command -> true height
    tau_measured_s: float  # command -> motion-capture height (adds the mocap latency)


def z_channel_linearisation(platform: Platform, mass_kg: float | None = None) -> ZChannelModel:
    """Analytic linearisation of the simulated z channel at hover (mass defaults to the start-of-flight mass).

    Derivation: per-motor thrust f = F u^2 around u_h gives df = 2 F u_h du; four motors and the fixed
    command scaling ``z_command_to_motor`` give ``dF_total = z_command_thrust_n * dz_cmd`` at the nominal
    mass. With m z'' = F_total - m g - alpha_z z' (quadratic drag vanishes at zero speed, and the
    rotor-speed dependence of the linear drag multiplies a zero velocity) the plant is
    (dF/du / alpha_z) / (s (m / alpha_z s + 1)), in series with the motors' first-order lag and dead times.
    ``alpha_z`` is the sum of the onboard velocity damping c and the aerodynamic drag. The onboard part
    passes through the motors' dead time and lag, exp(-tau_m s) / (T_prop s + 1) ~ 1 - (tau_m + T_prop) s
    at the frequencies T1 lives at, so it also takes c (tau_m + T_prop) off the apparent mass:
    ``T1 = (m - c (tau_m + T_prop)) / alpha_z`` (the step-response test checks the result).
    """
    mass = platform.total_mass_kg if mass_kg is None else mass_kg
    alpha_z = platform.vertical_damping_n_per_mps
    u_h = platform.hover_command(mass)
    thrust_per_cmd = 8.0 * platform.max_thrust_per_motor_n * u_h * platform.z_command_to_motor
    tau = platform.motor_dead_time_s + platform.z_command_delay_s
    lag = platform.motor_dead_time_s + platform.motor_time_constant_s
    t1 = (mass - platform.z_velocity_damping_n_per_mps * lag) / alpha_z
    return ZChannelModel(k_eq=thrust_per_cmd / alpha_z, t_prop_s=platform.motor_time_constant_s,
                         t1_s=t1, tau_s=tau, tau_measured_s=tau + platform.mocap.latency_s)


def available_profiles() -> list[str]:
    """Names of the shipped profiles."""
    return sorted(p.stem for p in PROFILE_DIR.glob('*.yaml'))


def load_platform(name_or_path: str | Path | dict | Platform) -> Platform:
    """Load a profile by shipped name (``'qdrone'``), by YAML/JSON path, or from a dict.

    Raises :class:`ConfigError` naming the file/field on a bad profile or an unknown name.
    """
    if isinstance(name_or_path, Platform):
        return name_or_path
    if isinstance(name_or_path, dict):
        return build(Platform, name_or_path, 'platform')
    text = str(name_or_path)
    path = Path(text)
    if not (path.suffix in ('.yaml', '.yml', '.json') or path.exists()):
        path = PROFILE_DIR / f'{text}.yaml'
        if not path.exists():
            raise ConfigError(f'platform: unknown profile {text!r} (shipped: {", ".join(available_profiles())}; '
                              'or pass a path to a YAML file)')
    data = read_mapping(path, 'platform')
    data.setdefault('name', path.stem)
    return build(Platform, data, f'platform({path.name})')
