"""sim_node's parameters (the node is hdi_detector.nodes.sim_node, its lock-step mode nodes.sim_lockstep).

Declared with :func:`hdi_detector.nodes.parameters.declare_parameters`: :class:`SimNodeParams` at start-up,
:class:`SimGainParams` once the simulator is built (their defaults are the platform profile's).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from hdi_detector.nodes.lockstep import RESUME_TOPIC, STEP_S, TIMEOUT_S
from hdi_detector.nodes.parameters import param


@dataclass(frozen=True)
class SimNodeParams:
    """Read at start-up (read-only): the flight, the pacing, the start, fault injection, lock-step, the bag."""

    scenario: str = param('hover', 'Scenario: a shipped name (hover, pull, twist, wind, payload_handover, mixed) or a '
                          'YAML/JSON path.', read_only=True)
    platform: str = param('', "Platform profile name (qdrone, qdrone_payload) or YAML path; '' = the scenario's "
                          'platform.', read_only=True)
    seed: int = param(0, 'Seed of the numpy Generator behind every random draw (noise, gusts, dropouts).',
                      (0, 2 ** 31 - 1), read_only=True)
    real_time_factor: float = param(1.0, 'Sim seconds per wall second (1.0 = real time; larger for tests with '
                                    'consumers on use_sim_time).', (0.01, 100.0), read_only=True)
    clock_period_s: float = param(0.002, 'Wall period of the stepping timer and of /clock [s].', (0.0005, 0.1),
                                  read_only=True)
    max_lag_s: float = param(1.0, 'Wall-time backlog after which pending steps are dropped rather than caught up '
                             '[s].', (0.01, 10.0), read_only=True)
    stop_at_end: bool = param(False, "Shut the node down when the scenario's duration is reached (else keep "
                              'flying).', read_only=True)
    wait_for_subscribers: tuple[str, ...] = param(('',), (
        "Hold sim time at 0 until these published topics have matched subscribers: 'topic' (at least one) or "
        "'topic:N' (at least N); empty = start at once. Without it the first second of a flight on a loaded machine "
        'reaches nobody (DDS endpoint discovery).'), read_only=True)
    wait_settle_s: float = param(0.5, (
        'Hold this much longer once wait_for_subscribers have matched [s wall]: the publisher side matches first, '
        'the subscriber side accepts samples only once it has matched the publisher too.'), (0.0, 10.0),
        read_only=True)
    wait_timeout_s: float = param(30.0, 'Start anyway (with a warning) after waiting this long for '
                                  'wait_for_subscribers [s wall].', (0.0, 600.0), read_only=True)
    # Fault injection for tests and demos: sensor streams that stop for a while (sim time [start, end] s).
    imu_outage_s: tuple[float, ...] = param((0.0, 0.0), 'IMU stream stops (not published) in this sim-time window; '
                                            '[0.0, 0.0] = none', read_only=True)
    mocap_outage_s: tuple[float, ...] = param((0.0, 0.0), 'mocap stream stops in this sim-time window; [0.0, 0.0] = '
                                              'none', read_only=True)
    motor_rate_hz: float = param(1000.0, (
        'Rate motor_commands is published at [Hz] (the commands are computed at the physics rate); a flight '
        "controller's actuator stream is often 250 Hz, and fewer messages leave the onboard nodes more CPU"),
        (1.0, 20000.0), read_only=True)
    lockstep: bool = param(False, (
        'Lock-step: advance sim time one lockstep_step_s batch at a time, each once the lock-step participants '
        '(onboard nodes with lockstep:=true) have consumed the previous one; real_time_factor is then the fastest '
        'pace. false: real time, paced by the wall clock.'), read_only=True)
    lockstep_step_s: float = param(STEP_S, (
        'Sim time per lock-step batch [s]: the feature step (100 Hz), so each batch ends on the IMU sample that '
        'closes a feature step and the detection of that step is back before the next.'), (0.0005, 1.0),
        read_only=True)
    lockstep_timeout_s: float = param(TIMEOUT_S, (
        'Wall time a batch (or a pause, or the start) may wait for the participants before the node ends with exit '
        'status 3, naming what is missing [s].'), (0.1, 3600.0), read_only=True)
    lockstep_participants: tuple[str, ...] = param(('',), (
        "Fully qualified names of the nodes (e.g. '/estimator_node') whose first ack sim time waits for before it "
        'starts; empty = start without waiting.'), read_only=True)
    lockstep_pause_timeout_s: float = param(300.0, (
        f'Wall time a pause may wait for {RESUME_TOPIC} before the node ends with exit status 3 [s] (the '
        'harness may restart a node there).'), (0.1, 3600.0), read_only=True)
    pause_at_s: tuple[float, ...] = param((-1.0,), (
        f'Lock-step: hold sim time at these instants [s] until {RESUME_TOPIC} carries a time at or after '
        'them; negative entries are ignored.'), read_only=True)
    bag: str = param('', (
        'Write every message this node publishes (CDR, as sent) into this new bag, log time = sim time of '
        "publication: the flight's ground truth and sensor streams, lossless whatever the load ('' = none)."),
        read_only=True)


_PROFILE = "the platform profile's"


@dataclass(frozen=True)
class SimGainParams:
    """The altitude PD gains the vehicle flies, settable at run time (sysid_node hands the MRFT-tuned ones over with
    vehicle_gains 'sim'); reading them tells what is flown. Declared once the simulator is built."""

    kp_z: float = param(math.nan, "altitude PD gain kp_z flown now [z command units per m]; default the platform "
                        "profile's", (0.0, 1000.0), default_from=_PROFILE)
    kd_z: float = param(math.nan, "altitude PD gain kd_z flown now [z command units per m/s]; default the platform "
                        "profile's", (0.0, 1000.0), default_from=_PROFILE)


def outage_window(name: str, value: tuple[float, ...]) -> tuple[float, float] | None:
    """An ``*_outage_s`` parameter as a [start_s, end_s) window; None when empty; ValueError when malformed."""
    if len(value) != 2 or not value[0] <= value[1]:
        raise ValueError(f'parameter {name} must be [start_s, end_s] with start <= end, got {list(value)}')
    return (value[0], value[1]) if value[1] > value[0] else None


def subscriber_counts(entries: tuple[str, ...]) -> dict[str, int]:
    """``wait_for_subscribers`` as {topic: matched subscribers needed}; ValueError on a malformed entry."""
    counts: dict[str, int] = {}
    for entry in (e.strip() for e in entries):
        if not entry:
            continue
        topic, sep, n = entry.partition(':')
        if sep and not (n.isdigit() and int(n) >= 1):
            raise ValueError(f"wait_for_subscribers entry {entry!r} is not 'topic' or 'topic:N' with N >= 1")
        counts[topic.strip('/')] = int(n) if sep else 1
    return counts
