"""One identification run as the node drives it: hover check, relay, limits, abort, result (rclpy-free).

Life cycle: ``check_hover`` -> ``start`` -> ``update`` per measurement (returns the relay command, or
an abort) -> ``tick`` from a timer (measurement timeout, duration) -> ``finish`` (identification on
the recorded run). An abort or a finished run always ends with ``active = False`` so the caller
restores the altitude controller.

Where the relay runs (``relay_on_vehicle``):
- False: the session's own :class:`MrftRelay` computes the command from each measurement; the loop
  then holds the transport delay to the vehicle and back.
- True: the vehicle runs the relay (ControllerOverride MODE_MRFT, see ``hdi_detector.sim.vehicle_relay``); ``update``
  only records the measurement and checks the limits, and returns the request to (re-)send.
Either way the input record comes from the vehicle's report of what it applied and when
(``applied``, the control/override_applied echo), so the identified dead time is the plant's from
the applied command to the measurement's capture stamp, without the transport. Without any report
(a vehicle that does not echo), the session's own commands at the measurement stamps are used
(relay on the node only; the transport delay is then inside the identified tau).

Two experiments in one run (``second_config``): after half of ``max_duration_s`` the relay changes to
the second settings (the vehicle's relay restarts on the new request; its reports carry the beta
they were produced with). The record is then split there into two contiguous experiments, which
``identify`` measures one by one and fits jointly in the time domain.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from hdi_detector.sysid.identify import IdentificationResult, MrftRecord, identify
from hdi_detector.sysid.mrft import MrftConfig, MrftRelay


class Phase(Enum):
    """Where a session is."""

    IDLE = 'idle'
    RUNNING = 'running'
    DONE = 'done'          # ran its duration, waiting for / holding the identification
    ABORTED = 'aborted'


# A gap in the z measurement that aborts a run, by where the relay runs (SessionLimits.measurement_timeout_s 0):
# on the vehicle its own guards bound the run (max_excursion_m, 1 s without a request) and a loaded onboard
# computer stalls for up to a second; with the relay here the loop is open during the gap.
MEASUREMENT_TIMEOUT_S = {True: 1.5, False: 0.25}


@dataclass(frozen=True)
class SessionLimits:
    """Safety bounds and the hover condition (sysid_node's parameters of the same names default to these).

    max_duration_s: relay time (the run then ends and is identified); max_excursion_m: |z error| that
    aborts; measurement_timeout_s: a gap in the z measurement that aborts (0 = MEASUREMENT_TIMEOUT_S, by
    where the relay runs); hover_*: the start condition (measured speed, z error and age of the last state
    estimate: a loaded onboard computer runs the estimator a few hundred ms behind).
    """

    max_duration_s: float = 10.0
    max_excursion_m: float = 0.25
    measurement_timeout_s: float = 0.0
    hover_max_speed_mps: float = 0.2
    hover_max_z_error_m: float = 0.1
    hover_max_age_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ('max_duration_s', 'max_excursion_m', 'measurement_timeout_s', 'hover_max_speed_mps',
                     'hover_max_z_error_m', 'hover_max_age_s'):
            v = getattr(self, name)
            if not (math.isfinite(v) and (v > 0 or (v == 0 and name == 'measurement_timeout_s'))):
                raise ValueError(f'{name} must be finite and > 0, got {v}')


@dataclass
class StepOutput:
    """What the caller publishes: the override (active, command) and whether the run ended (with why)."""

    active: bool
    command: float = 0.0
    ended: bool = False
    abort_reason: str = ''


@dataclass
class SysidSession:
    """One run at a time; see the module docstring."""

    relay_config: MrftConfig
    limits: SessionLimits = field(default_factory=SessionLimits)
    relay_on_vehicle: bool = False
    second_config: MrftConfig | None = None
    phase: Phase = Phase.IDLE
    abort_reason: str = ''
    rejected_samples: int = 0

    def __post_init__(self) -> None:
        self._relay = MrftRelay(self.relay_config)
        self._t: list[float] = []
        self._e: list[float] = []
        self._u: list[float] = []          # own relay command per measurement (relay on the node)
        self._applied_t: list[float] = []  # the vehicle's report: command in force from stamp on
        self._applied_u: list[float] = []
        self._applied_beta: list[float] = []
        self._switched_at = math.nan       # stamp of the change to the second experiment
        self._t0 = math.nan
        self._last_meas_s = math.nan
        self._timeout_strikes = 0

    @staticmethod
    def check_hover(limits: SessionLimits, now_s: float, state_stamp_s: float | None, speed_mps: float,
                    z_error_m: float) -> tuple[bool, str]:
        """Whether the vehicle hovers (start condition); (ok, reason)."""
        if state_stamp_s is None:
            return False, 'no state estimate received yet'
        age = now_s - state_stamp_s
        if not age <= limits.hover_max_age_s:
            return False, f'state estimate is {age:.3f} s old (max {limits.hover_max_age_s})'
        if not (math.isfinite(speed_mps) and speed_mps <= limits.hover_max_speed_mps):
            return False, f'not hovering: speed {speed_mps:.3f} m/s (max {limits.hover_max_speed_mps})'
        if not (math.isfinite(z_error_m) and abs(z_error_m) <= limits.hover_max_z_error_m):
            return False, f'not hovering: z error {z_error_m:.3f} m (max {limits.hover_max_z_error_m})'
        return True, 'hovering'

    @property
    def measurement_timeout_s(self) -> float:
        """The gap in the z measurement that aborts a run: the limit, or where it is 0 the one for where the
        relay runs."""
        return self.limits.measurement_timeout_s or MEASUREMENT_TIMEOUT_S[self.relay_on_vehicle]

    @property
    def running(self) -> bool:
        """True while the relay is in control."""
        return self.phase is Phase.RUNNING

    @property
    def elapsed_s(self) -> float:
        """Relay time so far."""
        return (self._t[-1] - self._t0) if self._t else 0.0

    def start(self, now_s: float) -> None:
        """Begin a run at now_s (the caller has checked the hover condition)."""
        if self.running:
            raise RuntimeError('a run is already in progress')
        self._relay = MrftRelay(self.relay_config)
        self._t, self._e, self._u = [], [], []
        self._applied_t, self._applied_u, self._applied_beta = [], [], []
        self._switched_at = math.nan
        self._t0 = now_s
        self._last_meas_s = now_s
        self._timeout_strikes = 0
        self.abort_reason = ''
        self.phase = Phase.RUNNING

    def abort(self, reason: str) -> StepOutput:
        """Stop now and hand the controller back."""
        if self.running:
            self.phase = Phase.ABORTED
            self.abort_reason = reason
        return StepOutput(active=False, ended=True, abort_reason=reason)

    def update(self, stamp_s: float, z_error_m: float, received_s: float | None = None) -> StepOutput:
        """One z measurement (error = setpoint - measured z, header-stamped); returns the override to publish.

        received_s: the caller's clock at reception (for the measurement timeout of ``tick``, which
        runs on that clock); defaults to stamp_s.
        """
        if not self.running:
            return StepOutput(active=False)
        if not (math.isfinite(stamp_s) and math.isfinite(z_error_m)):
            self.rejected_samples += 1
            return StepOutput(active=True, command=self._last_command())
        if self._t and stamp_s <= self._t[-1]:
            self.rejected_samples += 1   # out-of-order or duplicate stamp: keep the last command
            return StepOutput(active=True, command=self._last_command())
        if abs(z_error_m) > self.limits.max_excursion_m:
            return self.abort(f'altitude excursion {z_error_m:+.3f} m beyond {self.limits.max_excursion_m} m')
        if (self.second_config is not None and math.isnan(self._switched_at)
                and stamp_s - self._t0 >= 0.5 * self.limits.max_duration_s):
            self._switched_at = stamp_s
            self._relay = MrftRelay(self.second_config)
        u = self.current_config.h if self.relay_on_vehicle else self._relay.update(stamp_s, z_error_m)
        self._t.append(stamp_s)
        self._e.append(z_error_m)
        self._u.append(u)
        self._last_meas_s = stamp_s if received_s is None else received_s
        if stamp_s - self._t0 >= self.limits.max_duration_s:
            self.phase = Phase.DONE
            return StepOutput(active=False, ended=True)
        return StepOutput(active=True, command=u)

    @property
    def current_config(self) -> MrftConfig:
        """The relay settings in force (the second experiment's after the change)."""
        return self.relay_config if math.isnan(self._switched_at) else self.second_config

    def _last_command(self) -> float:
        if self.relay_on_vehicle:
            return self.current_config.h
        return self._u[-1] if self._u else 0.0

    def applied(self, stamp_s: float, active: bool, command: float, beta: float = math.nan) -> StepOutput | None:
        """The vehicle's report (control/override_applied): ``command`` in force from ``stamp_s`` on
        (``beta``: that of the relay that produced it, when the vehicle says).

        Recorded while a run is in progress; the vehicle ending a relay it runs aborts the run
        (returns the abort to publish), otherwise None.
        """
        if not self.running:
            return None
        if not (math.isfinite(stamp_s) and math.isfinite(command)):
            self.rejected_samples += 1
            return None
        if not active:
            if self.relay_on_vehicle and self._applied_t:
                return self.abort('the vehicle ended the relay (control/override_applied inactive)')
            return None
        if self._applied_t and stamp_s < self._applied_t[-1]:
            self.rejected_samples += 1
            return None
        self._applied_t.append(float(stamp_s))
        self._applied_u.append(float(command))
        self._applied_beta.append(float(beta))
        return None

    @property
    def vehicle_reports(self) -> int:
        """Applied-command reports recorded in this run."""
        return len(self._applied_t)

    def loop_delay_s(self) -> np.ndarray:
        """Relay on the node with vehicle reports: per switch, applied stamp minus the measurement stamp
        the switch was decided on (the transport delay in the loop); empty otherwise."""
        if self.relay_on_vehicle or not self._applied_t or len(self._u) < 2:
            return np.array([])
        t, u = np.array(self._t), np.array(self._u)
        at, au = np.array(self._applied_t), np.array(self._applied_u)
        sw = np.flatnonzero(np.abs(np.diff(u)) > self.relay_config.h) + 1
        out = []
        for i in sw:
            j = np.flatnonzero((at >= t[i]) & (np.abs(au - u[i]) < 1e-9))
            if j.size:
                out.append(at[j[0]] - t[i])
        return np.array(out)

    def tick(self, now_s: float) -> StepOutput | None:
        """Timer check: measurement timeout aborts; None while nothing changes."""
        if not self.running:
            return None
        timeout_s = self.measurement_timeout_s
        if now_s - self._last_meas_s > timeout_s:
            # Only on the second tick in a row: after the node itself stalls (a loaded computer), the executor
            # may run this timer before the measurements queued meanwhile; they arrive before the next tick.
            self._timeout_strikes += 1
            if self._timeout_strikes >= 2:
                return self.abort(f'no z measurement for {now_s - self._last_meas_s:.3f} s '
                                  f'(max {timeout_s} s)')
            return None
        self._timeout_strikes = 0
        if now_s - self._t0 > self.limits.max_duration_s + 1.0:
            return self.abort('run exceeded its duration without measurements to end it')
        return None

    def record(self) -> MrftRecord:
        """The run so far: the measurements with the input in force at each instant.

        With vehicle reports, the time axis is the union of the measurement stamps and the report
        stamps (the error linearly interpolated at the latter), so each switch sits where the vehicle
        applied it and the Fourier integral of the held input is exact; samples before the first
        report are dropped.
        """
        tt, ee, uu, _ = self._arrays()
        return MrftRecord(tt, ee, uu, self.relay_config.h, self.relay_config.beta)

    def records(self) -> list[MrftRecord]:
        """The run as its experiments: one, or two contiguous ones split at the change of settings."""
        tt, ee, uu, t_split = self._arrays()
        if not math.isfinite(t_split):
            return [MrftRecord(tt, ee, uu, self.relay_config.h, self.relay_config.beta)]
        i = int(np.searchsorted(tt, t_split))
        c1, c2 = self.relay_config, self.second_config
        return [MrftRecord(tt[:i], ee[:i], uu[:i], c1.h, c1.beta), MrftRecord(tt[i:], ee[i:], uu[i:], c2.h, c2.beta)]

    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(t, e, u, stamp from which the second experiment's input is in force, nan if none)."""
        t, e = np.array(self._t), np.array(self._e)
        if not self._applied_t:
            return t, e, np.array(self._u), self._switched_at
        at, au, ab = np.array(self._applied_t), np.array(self._applied_u), np.array(self._applied_beta)
        keep = (at >= (t[0] if t.size else np.inf)) & (at <= (t[-1] if t.size else -np.inf))
        tt = np.union1d(t[t >= at[0]], at[keep])
        ee = np.interp(tt, t, e) if t.size else tt * np.nan
        idx = np.searchsorted(at, tt, side='right') - 1
        t_split = math.nan
        if math.isfinite(self._switched_at):
            # The vehicle's first report from the second relay (by its beta), else the first one after the change.
            second = np.flatnonzero(np.isclose(ab, self.second_config.beta) & (at >= self._switched_at))
            if self.relay_on_vehicle and self.second_config.beta != self.relay_config.beta and second.size:
                t_split = float(at[second[0]])
            else:
                after = np.flatnonzero(at >= self._switched_at)
                t_split = float(at[after[0]]) if after.size else math.nan
        return tt, ee, au[idx], t_split

    def finish(self, model=None) -> IdentificationResult:
        """Identify from the recorded run (call after the run ended; heavy: not in a callback)."""
        if self.phase is Phase.ABORTED:
            return IdentificationResult(False, f'aborted: {self.abort_reason}')
        if len(self._t) < 10:
            return IdentificationResult(False, 'too few measurements recorded')
        if self.relay_on_vehicle and not self._applied_t:
            return IdentificationResult(False, 'the vehicle did not report the relay output (control/override_applied)')
        return identify(self.records(), model)
