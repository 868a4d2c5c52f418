"""The vehicle side of an MRFT run (ControllerOverride MODE_MRFT), rclpy-free.

Why the relay runs on the vehicle: closed through DDS, the relay's loop holds the transport from the
measurement to the identification node and back (measured here on two loaded cores: 25 to 180 ms of
sim time at real-time factor 1.0, median 50 to 90 ms, against the plant's own 54 ms dead time). That
delay is in the oscillation (slower, larger, aperiodic when it jitters), so the run drifted out of its
excursion limit or did not converge. On the vehicle the relay acts on each measurement as it arrives,
on the vehicle's clock, as in the offline simulation; the node only requests, refreshes and ends the
run, and identifies from the measurement stream and the vehicle's echo of what it applied.

:class:`VehicleRelay` holds one run: ``request`` (start / refresh / stop from the override message),
``step`` (the vehicle's clock and, when a measurement arrived, its error; returns the command to apply
or the reason the relay ended: request timed out, error beyond ``max_error``).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from hdi_detector.sim.simulator import CHANNEL_Z
from hdi_detector.sysid.mrft import MrftConfig, MrftRelay

DEFAULT_REQUEST_TIMEOUT_S = 1.0


@dataclass
class RelayStep:
    """What the vehicle does after one step: apply ``command`` (None = nothing new), or end the relay."""

    command: float | None = None
    ended: bool = False
    reason: str = ''


class VehicleRelay:
    """One vehicle-side MRFT relay at a time (see the module docstring)."""

    def __init__(self, request_timeout_s: float = DEFAULT_REQUEST_TIMEOUT_S) -> None:
        if not (math.isfinite(request_timeout_s) and request_timeout_s > 0):
            raise ValueError(f'request_timeout_s must be finite and > 0, got {request_timeout_s}')
        self.request_timeout_s = float(request_timeout_s)
        self._relay: MrftRelay | None = None
        self._max_error = 0.0
        self._last_request_s = -math.inf
        self._last_command: float | None = None
        self.runs_started = 0

    @property
    def running(self) -> bool:
        """True while the relay drives the channel."""
        return self._relay is not None

    @property
    def config(self) -> MrftConfig | None:
        """The running relay's settings (None when idle)."""
        return self._relay.config if self._relay is not None else None

    def request(self, now_s: float, active: bool, config: MrftConfig | None = None, max_error: float = 0.0) -> str:
        """A MODE_MRFT override message: 'started', 'refreshed' or 'stopped' ('' when nothing changed).

        A request with other settings than the running relay's restarts it. Raises ValueError on a
        negative or non-finite ``max_error`` or an active request without a config.
        """
        if not active:
            if self._relay is None:
                return ''
            self._relay = None
            return 'stopped'
        if config is None:
            raise ValueError('an active MRFT request needs a relay config')
        if not (math.isfinite(max_error) and max_error >= 0):
            raise ValueError(f'max_error must be finite and >= 0, got {max_error}')
        self._last_request_s = now_s
        self._max_error = float(max_error)
        if self._relay is not None and self._relay.config == config:
            return 'refreshed'
        self._relay = MrftRelay(config)
        self._last_command = None
        self.runs_started += 1
        return 'started'

    def step_on_sim(self, sim, setpoint_z_m: float | None, on_command: Callable[[float], None]) -> str | None:
        """After one physics step of ``sim`` (hdi_detector.sim.Simulator): step the relay on each mocap sample
        that arrived (its z error against ``setpoint_z_m``; none while the setpoint is unknown), put each new
        command on the simulator's z channel and report it with ``on_command(command)``. Returns the reason
        when the relay ended (None otherwise); the caller hands the channel back."""
        samples = sim.mocap_out if setpoint_z_m is not None else ()
        for sample in samples or (None,):
            out = self.step(sim.t_s, None if sample is None else setpoint_z_m - sample[3])
            if out.ended:
                return out.reason
            if out.command is not None:
                sim.set_override(CHANNEL_Z, True, out.command)
                on_command(out.command)
        return None

    def step(self, now_s: float, error: float | None) -> RelayStep:
        """Advance to ``now_s`` with the error of a measurement that arrived now (None: none arrived)."""
        if self._relay is None:
            return RelayStep()
        if now_s - self._last_request_s > self.request_timeout_s:
            self._relay = None
            return RelayStep(ended=True, reason=f'no MRFT request for {now_s - self._last_request_s:.3f} s '
                                                f'(timeout {self.request_timeout_s:g} s)')
        if error is None:
            return RelayStep()
        if not math.isfinite(error):
            return RelayStep()   # a bad sample keeps the last command
        if self._max_error > 0 and abs(error) > self._max_error:
            self._relay = None
            return RelayStep(ended=True, reason=f'error {error:+.3f} beyond {self._max_error:g}')
        u = self._relay.update(now_s, error)
        if u == self._last_command:
            return RelayStep()
        self._last_command = u
        return RelayStep(command=u)
