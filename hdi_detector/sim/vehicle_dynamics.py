"""The quadrotor's rigid body and aerodynamics: forces and torques of rotors, drag and a person; the integrator.

Modelled (the paper's section 3):

- Rigid body, eqs 5 to 7 in full (gyroscopic term included, not the decoupled eq 8): world ENU position
  and velocity, attitude quaternion [w, x, y, z] body FLU -> world ENU, body rates (:class:`VehicleState`).
- X-quad mixing of eq 4 with the MotorCommands numbering (1 rear-left CW, 2 rear-right CCW, 3 front-right
  CW, 4 front-left CCW): roll and pitch torques from the rotor thrusts on the arm, yaw from their reaction
  torque ``k_tau/k_f * f_i`` (eq 3), plus a constant yaw trim torque of the real airframe. The rotor
  thrusts themselves come from :mod:`hdi_detector.sim.actuators`.
- Drag (alpha, eq 6): per body axis on the air-relative velocity (so wind pushes through drag): a
  linear rotor-drag term proportional to the mean rotor speed (equal to ``drag_linear_n_per_mps`` at
  the nominal hover speed) plus a quadratic airframe term, both at the size of a 1.1 to 1.6 kg
  quadrotor's aerodynamics; rotational drag (lambda, eq 7) linear in the body rates. The large
  vertical damping that Table 2's T1 implies is the flight controller's inner climb-rate loop
  (:mod:`hdi_detector.sim.controller`), so a vertical gust pushes only through the aerodynamic part
  (doc/simulator.md).

Not modelled: ground contact and take-off (flights start hovering; free fall falls through z=0), blade
flapping and induced rotor drag beyond the lumped drag, ground effect, the payload's own swing and its
inertia/CoM shift (only its mass).

Integrator: semi-implicit (symplectic) Euler at the physics rate (1 kHz default): velocities first, then
positions and attitude (quaternion, renormalised) with the new velocities. At 1 kHz the step is 18x
shorter than the fastest time constant (T_prop 17.7 ms) and the attitude loop (crossover about 20 rad/s)
gets about 300 steps per period, so RK4 would change the response by far less than the model's own
uncertainty while costing 4x the force evaluations. The tests show it: a 4 kHz run of a pull differs from
the 1 kHz run by under 1 % of the pull's height error, and the z step response matches the analytic
linearisation to 2 %.

Every method works on plain floats (one flight) and unchanged on numpy arrays (one element per flight,
:class:`~hdi_detector.sim.simulator.BatchSimulator`).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hdi_detector.sim.platform import GRAVITY_MPS2, Platform

Vec3 = tuple[Any, Any, Any]
Vec4 = tuple[Any, Any, Any, Any]


@dataclass(slots=True)
class VehicleState:
    """The rigid body's state: position_m, velocity_mps (world ENU), q_wxyz (body FLU -> world ENU),
    angular_velocity_rps (body FLU). Each field is a tuple of floats (one flight) or of arrays (a batch)."""

    position_m: Vec3
    velocity_mps: Vec3
    q_wxyz: Vec4
    angular_velocity_rps: Vec3


class VehicleDynamics:
    """Rigid body plus aerodynamics of one airframe (or a batch sharing arm, inertia and rotational drag).

    ``param`` turns a list of per-flight values into one step parameter (a float, or an array in a batch);
    ``ideal`` (per flight) switches the yaw trim torque off.
    """

    def __init__(self, platforms: list[Platform], ideal: list[bool], param: Callable[[list], Any],
                 sqrt: Callable[[Any], Any]) -> None:
        p = platforms[0]
        self.arm_m = p.arm_length_m / math.sqrt(2.0)            # each rotor's lever about the x and y axes
        self.yaw_torque_per_thrust_m = p.yaw_torque_per_thrust_m
        self.inertia_kgm2 = p.inertia_kgm2
        self.rotational_drag_nm_per_radps = p.rotational_drag_nm_per_radps
        self.drag_linear_n_per_mps = tuple(param([pl.drag_linear_n_per_mps[i] for pl in platforms]) for i in range(3))
        self.drag_quadratic_n_per_m2ps2 = tuple(param([pl.drag_quadratic_n_per_m2ps2[i] for pl in platforms])
                                                for i in range(3))
        # The rotor drag scales with the mean rotor speed relative to the nominal hover (with the payload).
        self.inv_4_hover_speed = param([0.25 / pl.hover_command(pl.total_mass_kg) for pl in platforms])
        self.yaw_trim_torque_nm = param([0.0 if ok else pl.yaw_trim_torque_nm for pl, ok in zip(platforms, ideal)])
        self._sqrt = sqrt

    def accelerations(self, state: VehicleState, thrust_n: Vec4, motor_speeds: Vec4, force_n: Vec3,
                      torque_nm: Vec3, wind_mps: Vec3, mass_kg: Any) -> tuple[Vec3, Vec3, Vec3]:
        """(specific force body FLU [m/s^2], acceleration world ENU [m/s^2], angular acceleration body [rad/s^2]).

        ``thrust_n`` per rotor, ``motor_speeds`` in command units (for the rotor drag), ``force_n`` (world) and
        ``torque_nm`` (body) of the person, ``wind_mps`` world. The specific force is what an accelerometer at
        the centre of mass measures: thrust, drag and the person's force, without gravity.
        """
        vx, vy, vz = state.velocity_mps
        qw, qx, qy, qz = state.q_wxyz
        wx, wy, wz = state.angular_velocity_rps
        f1, f2, f3, f4 = thrust_n
        s1, s2, s3, s4 = motor_speeds
        fex, fey, fez = force_n
        tqx, tqy, tqz = torque_nm
        wnx, wny, wnz = wind_mps
        m = mass_kg
        ft = f1 + f2 + f3 + f4
        lar = self.arm_m
        tau_x = lar * (f1 - f2 - f3 + f4)
        tau_y = lar * (f1 + f2 - f3 - f4)
        tau_z = self.yaw_torque_per_thrust_m * (f1 - f2 + f3 - f4)
        r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
        r01 = 2.0 * (qx * qy - qw * qz)
        r02 = 2.0 * (qx * qz + qw * qy)
        r10 = 2.0 * (qx * qy + qw * qz)
        r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
        r12 = 2.0 * (qy * qz - qw * qx)
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        ax_, ay_, az_ = vx - wnx, vy - wny, vz - wnz      # air-relative velocity, world
        ubx = r00 * ax_ + r10 * ay_ + r20 * az_          # ... in body axes
        uby = r01 * ax_ + r11 * ay_ + r21 * az_
        ubz = r02 * ax_ + r12 * ay_ + r22 * az_
        # Linear (rotor) drag grows with the mean rotor speed (alpha(v, eta, Omega) of eq 8; stopped rotors
        # leave only the quadratic airframe drag); it equals drag_linear at the nominal hover speed.
        c1, c2 = self.drag_linear_n_per_mps, self.drag_quadratic_n_per_m2ps2
        rs = (s1 + s2 + s3 + s4) * self.inv_4_hover_speed
        dbx = -(c1[0] * rs + c2[0] * abs(ubx)) * ubx
        dby = -(c1[1] * rs + c2[1] * abs(uby)) * uby
        dbz = -(c1[2] * rs + c2[2] * abs(ubz)) * ubz
        # Specific force in the body frame (what the accelerometer measures): thrust + drag + person.
        sfx = (dbx + r00 * fex + r10 * fey + r20 * fez) / m
        sfy = (dby + r01 * fex + r11 * fey + r21 * fez) / m
        sfz = (ft + dbz + r02 * fex + r12 * fey + r22 * fez) / m
        acx = r00 * sfx + r01 * sfy + r02 * sfz
        acy = r10 * sfx + r11 * sfy + r12 * sfz
        acz = r20 * sfx + r21 * sfy + r22 * sfz - GRAVITY_MPS2
        jx, jy, jz = self.inertia_kgm2
        lam = self.rotational_drag_nm_per_radps
        dwx = (tau_x + tqx - lam[0] * wx - (jz - jy) * wy * wz) / jx
        dwy = (tau_y + tqy - lam[1] * wy - (jx - jz) * wz * wx) / jy
        dwz = (tau_z + tqz + self.yaw_trim_torque_nm - lam[2] * wz - (jy - jx) * wx * wy) / jz
        return (sfx, sfy, sfz), (acx, acy, acz), (dwx, dwy, dwz)

    def integrate(self, state: VehicleState, acceleration: Vec3, angular_acceleration: Vec3, dt_s: float) -> None:
        """Advance ``state`` in place by ``dt_s``: semi-implicit Euler (velocities, then positions and attitude)."""
        px, py, pz = state.position_m
        vx, vy, vz = state.velocity_mps
        qw, qx, qy, qz = state.q_wxyz
        wx, wy, wz = state.angular_velocity_rps
        acx, acy, acz = acceleration
        dwx, dwy, dwz = angular_acceleration
        dt = dt_s
        vx = vx + acx * dt
        vy = vy + acy * dt
        vz = vz + acz * dt
        h = 0.5 * dt
        wx = wx + dwx * dt
        wy = wy + dwy * dt
        wz = wz + dwz * dt
        nw = qw + h * (-qx * wx - qy * wy - qz * wz)
        nx = qx + h * (qw * wx + qy * wz - qz * wy)
        ny = qy + h * (qw * wy - qx * wz + qz * wx)
        nz = qz + h * (qw * wz + qx * wy - qy * wx)
        inv = 1.0 / self._sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        state.position_m = (px + vx * dt, py + vy * dt, pz + vz * dt)
        state.velocity_mps = (vx, vy, vz)
        state.q_wxyz = (nw * inv, nx * inv, ny * inv, nz * inv)
        state.angular_velocity_rps = (wx, wy, wz)
