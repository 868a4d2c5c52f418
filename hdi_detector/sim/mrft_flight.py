"""MRFT on the project simulator's z channel, in process (the identification itself is ``hdi_detector.sysid``).

The relay runs on every motion-capture sample as the node would: error = setpoint z - measured z,
and its output replaces the altitude controller's z command through ``Simulator.set_override``
(channel Z) from that sample until the next one. Both streams are stamped with the time at which
the relay acts (mocap arrival), so the identified dead time is that from the command to the
measured height (the simulator's ``tau_measured_s``).
"""
from __future__ import annotations

import math

import numpy as np

from hdi_detector.sysid.identify import MrftRecord
from hdi_detector.sysid.mrft import MrftConfig, MrftRelay


def hover_scenario(duration_s: float, altitude_m: float = 1.0, sensor_noise: bool = True, events: tuple = ()):
    """A hover scenario at ``altitude_m`` (no wind)."""
    from hdi_detector.sim import Scenario, Waypoint

    return Scenario(duration_s=duration_s, name='sysid_hover', setpoints=(Waypoint(0.0, (0.0, 0.0, altitude_m), 0.0),),
                    sensor_noise=sensor_noise, events=events)


def run_mrft_on_sim(platform: str, config: MrftConfig, duration_s: float, rng: np.random.Generator,
                    settle_s: float = 1.0, sensor_noise: bool = True, altitude_m: float = 1.0) -> MrftRecord:
    """Hover ``settle_s`` on the simulator's controller, then ``duration_s`` of MRFT on z; return the record."""
    from hdi_detector.sim import CHANNEL_Z, Simulator

    sim = Simulator(platform, hover_scenario(settle_s + duration_s + 0.01, altitude_m, sensor_noise), rng,
                    record=False)
    relay = MrftRelay(config)
    n_steps = int(round((settle_s + duration_s) / sim.dt_s))
    t_rec, e_rec, u_rec = [], [], []
    for _ in range(n_steps):
        sim.step()
        t = sim.t_s
        if t < settle_s:
            continue
        for sample in sim.mocap_out:
            e = altitude_m - sample[3]
            u = relay.update(t, e)
            sim.set_override(CHANNEL_Z, True, u)
            t_rec.append(t - settle_s)
            e_rec.append(e)
            u_rec.append(u)
    sim.set_override(CHANNEL_Z, False)
    return MrftRecord(np.array(t_rec), np.array(e_rec), np.array(u_rec), config.h, config.beta)


def run_session_on_sim(platform: str, first: MrftConfig, second: MrftConfig | None, duration_s: float,
                       rng: np.random.Generator, settle_s: float = 1.5, altitude_m: float = 1.0,
                       max_error_m: float = 0.25) -> list[MrftRecord]:
    """The live pipeline in process: the relay on the vehicle (``VehicleRelay`` on each mocap arrival, as
    sim_node runs it) and the node's ``SysidSession`` (measurements on their capture stamps, the input from
    the vehicle's reports, the second experiment after half the run); returns the session's records."""
    from hdi_detector.sim import CHANNEL_Z, Simulator
    from hdi_detector.sysid.session import SessionLimits, SysidSession
    from hdi_detector.sim.vehicle_relay import VehicleRelay

    sim = Simulator(platform, hover_scenario(settle_s + duration_s + 1.0, altitude_m), rng, record=False)
    session = SysidSession(first, SessionLimits(max_duration_s=duration_s, max_excursion_m=max_error_m),
                           relay_on_vehicle=True, second_config=second)
    vehicle = VehicleRelay()
    while session.phase.value in ('idle', 'running') and sim.t_s < settle_s + duration_s + 0.5:
        sim.step()
        if sim.t_s >= settle_s and session.phase.value == 'idle':
            session.start(sim.t_s)
        for sample in sim.mocap_out:
            if session.running:   # the node: record, refresh the request (no transport delay here)
                out = session.update(sample[0], altitude_m - sample[3], sim.t_s)
                vehicle.request(sim.t_s, out.active, session.current_config if out.active else None, max_error_m)
                if not out.active:
                    sim.set_override(CHANNEL_Z, False)
        if vehicle.running:   # the vehicle: its relay on the samples that arrived
            if vehicle.step_on_sim(sim, altitude_m,
                                   lambda u: session.applied(sim.t_s, True, u, vehicle.config.beta)) is not None:
                sim.set_override(CHANNEL_Z, False)
                session.applied(sim.t_s, False, 0.0, math.nan)
    return session.records()
