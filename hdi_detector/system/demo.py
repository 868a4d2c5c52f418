"""The demo (README's first command): a simulated handover through the real node graph.

The simulated QDrone with gripper and cup hovers in gusty wind (up to 3 m/s); a person twists it
(no release); a person pulls it down; the detector confirms the pull, the gripper node holds the
position and releases the cup through the simulated AX-12A on a pseudo-terminal. Every node is a
separate process talking over DDS on loopback, on sim time. The demo prints a timeline, records
the flight as a rosbag2 bag, writes a PNG figure, and exits non-zero if the handover failed.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import datetime, timezone
from collections.abc import Callable, Sequence
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, String

from hdi_detector import cli
from hdi_detector.rosio.bag import read_bag
from hdi_detector.rosio.stamps import time_s
from hdi_detector.nodes import lockstep as ls
from hdi_detector.ros_env import enforce_loopback
from hdi_detector.system.bringup import ONBOARD_NODES, SENSOR_SUBSCRIBERS, onboard_specs, platform_params_file, sim_specs
from hdi_detector.system.playback import merge_bags
from hdi_detector.system.processes import NodeSpec, ProcessGroup, wait_for
from hdi_detector.rosio.topics import FLIGHT_RECORD_TOPICS, GROUND_TRUTH_TOPICS, SENSOR_TOPICS
from hdi_detector.system.timeline import build_timeline, format_timeline, handover_verdict, plot_flight

DEFAULT_SCENARIO = 'demo_handover'
# Recorded outputs of the onboard nodes, which exist before the simulator starts (the recorder must have matched
# them by then): feature_node, detector_node, gripper_node; and of the optional nodes.
ONBOARD_OUTPUTS = ('features', 'detection', 'gripper/state')
SIM_SERVO_COMM_FAILURES = 10   # gripper_node's max_comm_failures in simulated flights (its default, for real hardware: 3)
EXTRA_OUTPUTS = {'sysid_node': ('control/override', 'sysid/result')}


def scenario_duration_s(scenario: str) -> float:
    """Duration of a shipped scenario name or scenario file."""
    from hdi_detector.sim.scenario import load_scenario
    return float(load_scenario(scenario).duration_s)


def run_flight(out_dir: Path, platform: str, scenario: str, real_time_factor: float,
               domain_id: int | None = None, overrides: dict | None = None, wall_timeout_s: float = 300.0,
               progress: bool = True, extra_nodes: tuple[str, ...] = (),
               actions: Sequence[tuple[float, Callable[[ProcessGroup, Node], object]]] = (),
               lockstep: bool = False, end_s: float | None = None) -> dict:
    """Fly one scenario through the real node graph, record it, and return the summary dict.

    Used by the demo and by the system tests. ``overrides`` maps node names to parameter dicts.
    ``actions`` are ``(sim_time_s, fn(group, monitor_node))`` run once when sim time passes
    ``sim_time_s`` (e.g. stop the servo process, restart a node, call a service).

    ``lockstep``: sim_node and the onboard nodes run lock-step (:mod:`hdi_detector.nodes.lockstep`), so the
    flight's outcome does not depend on the machine's load; ``real_time_factor`` is then the fastest pace. Sim
    time holds at each action's instant until the action has run (and a node it restarted has announced itself),
    and at the scenario's end. The summary's ``messages`` compares what the recorder received per topic with
    what the nodes published (their ``published`` summary lines). ``end_s``: end the flight at this sim time,
    before the scenario's end (lock-step: sim time holds there; a test flies only as long as it asserts on).
    """
    enforce_loopback()
    out_dir.mkdir(parents=True, exist_ok=True)
    duration_s = scenario_duration_s(scenario) if end_s is None else min(float(end_s), scenario_duration_s(scenario))
    overrides = {k: dict(v) if isinstance(v, dict) else v for k, v in (overrides or {}).items()}
    servo_link = out_dir / 'ax12'
    overrides.setdefault('gripper_node', {}).setdefault('port', str(servo_link))
    # The simulated AX-12A is a Python process sharing the CPU with the whole graph: when the flight starts on a
    # loaded 2-core machine it has gone unanswered for 0.3 s (9 rx timeouts in a row), which the gripper, as it
    # must with real hardware, latches as FAULT (no release, no handover). A real servo answers in microseconds;
    # here the link may stay silent up to SIM_SERVO_COMM_FAILURES transactions (about 1 s) before FAULT.
    overrides['gripper_node'].setdefault('max_comm_failures', SIM_SERVO_COMM_FAILURES)
    participants = ONBOARD_NODES + tuple(extra_nodes)
    if lockstep:
        for name in participants:
            overrides.setdefault(name, {})['lockstep'] = True
        # The recorder takes part too: a pause (an action) comes only once the record has the step before it.
        overrides['sim_node'] = {'lockstep': True,
                                 'lockstep_participants': ['/' + n for n in participants + ('recorder',)],
                                 'pause_at_s': sorted({float(t) for t, _ in actions} | {duration_s}),
                                 **overrides.get('sim_node', {})}
    group = ProcessGroup(out_dir / 'logs', domain_id)
    bag_path = out_dir / 'flight_bag'
    # sim_node writes what it publishes itself (sensors, ground truth: lossless whatever the load; best-effort
    # streams reach a starved recorder only as far as DDS's socket and shared-memory queues hold); the recorder
    # takes the onboard nodes' (reliable) outputs; both are merged into flight_bag after the flight.
    sim_bag, onboard_bag = out_dir / 'sim_bag', out_dir / 'onboard_bag'
    sim_topics = set(SENSOR_TOPICS) | set(GROUND_TRUTH_TOPICS) | {'control/override_applied'}
    overrides['sim_node'] = {'bag': str(sim_bag), **overrides.get('sim_node', {})}
    summary: dict = {'scenario': scenario, 'platform': platform, 'bag': str(bag_path), 'logs': str(out_dir / 'logs')}
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = rclpy.create_node('demo_monitor', context=ctx, parameter_overrides=[Parameter('use_sim_time', value=True)])
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    sim_time = {'t': 0.0, 'paused': -1.0}
    node.create_subscription(Clock, '/clock', lambda m: sim_time.update(t=time_s(m.clock)), 10)
    acks: dict[str, ls.Ack] = {}   # lock-step participant -> its newest ack
    if lockstep:
        node.create_subscription(ls.ack_type(), ls.ACK_TOPIC,
                                 lambda m: acks.__setitem__(m.name.lstrip('/'), ls.ack_from_msg(m)), ls.ack_qos(True))
        resume = node.create_publisher(Float64, ls.RESUME_TOPIC, ls.resume_qos())
        left = node.create_publisher(String, ls.LEFT_TOPIC, ls.resume_qos(depth=20))
        node.create_subscription(Float64, ls.PAUSED_TOPIC, lambda m: sim_time.update(paused=m.data), ls.resume_qos())

    def announced(names) -> bool:
        """Every running participant among ``names`` has acked from its current process (sim_node then waits,
        before its next step, until a restarted node's links are matched)."""
        for n in names:
            if n in group.procs and group.procs[n].poll() is None:
                ack = acks.get(n)
                if ack is None or not ack.incarnation.startswith(f'{group.procs[n].pid}-'):
                    return False
        return True

    def settle_action() -> None:
        """Lock-step, after an action: its service calls answered, (re)started participants connected."""
        restarted = any(n in group.procs and group.procs[n].poll() is None and n in acks
                        and not acks[n].incarnation.startswith(f'{group.procs[n].pid}-') for n in participants)
        until = time.monotonic() + 60.0
        while time.monotonic() < until and (any(c._pending_requests for c in node.clients)
                                            or not announced(participants)):
            executor.spin_once(timeout_sec=0.05)
        if restarted:
            # sim_node must have the new node's ack before the resume (another writer: no order between them),
            # so that it checks the new links before its next step.
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
    try:
        # The recorder is a process of its own: at 1 kHz it must not share a GIL with anything.
        recorder_ready = out_dir / 'recorder.ready'
        recorder_ready.unlink(missing_ok=True)
        group.start(NodeSpec('recorder', 'recorder', params={
            'bag': str(onboard_bag), 'use_sim_time': True,
            'topics': [t for t in FLIGHT_RECORD_TOPICS if t not in sim_topics],
            'wait_for_publishers': list(ONBOARD_OUTPUTS) + [t for n in extra_nodes for t in EXTRA_OUTPUTS.get(n, ())],
            'ready_file': str(recorder_ready), 'lockstep': lockstep}))
        servo, sim = sim_specs(platform, scenario, real_time_factor, servo_link, overrides, SENSOR_SUBSCRIBERS)
        group.start(servo)
        if not wait_for(servo_link.exists, 15.0):
            raise RuntimeError(f'simulated AX-12A did not come up: {group.log_text("ax12_sim")[-2000:]}')
        wanted = ONBOARD_NODES + extra_nodes + ('recorder',)
        for spec in onboard_specs(platform, use_sim_time=True, overrides=overrides, nodes=ONBOARD_NODES + extra_nodes):
            group.start(spec)
        # The sim is the clock: start it only when the onboard nodes are up and discovered.
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
            if set(wanted) <= set(node.get_node_names()):
                break
            if group.dead():
                raise RuntimeError(f'a node exited during start-up: {group.dead()}')
        missing = set(wanted) - set(node.get_node_names())
        if missing:
            raise RuntimeError(f'nodes did not come up within 60 s: {sorted(missing)}')
        # Known names are not matched endpoints: without this a loaded machine loses the first second of the
        # onboard nodes' outputs from the record (seen: a detector stopped at 1 s left no detection in the bag).
        if not wait_for(recorder_ready.exists, max(1.0, deadline - time.monotonic())):
            raise RuntimeError(f'the recorder did not match the onboard publishers: {group.log_text("recorder")[-2000:]}')
        group.start(sim)
        wall_start = time.monotonic()
        last_print = -1.0
        pending = sorted(actions, key=lambda a: a[0])
        stopped_on_purpose: set[str] = set()
        summary['actions'] = []
        while (sim_time['paused' if lockstep else 't'] < duration_s - 1e-6
               and time.monotonic() - wall_start < wall_timeout_s):
            executor.spin_once(timeout_sec=0.02)
            # Lock-step: act once sim_node holds at the instant (the step before it consumed), not on /clock alone.
            acted = None
            while pending and sim_time['paused' if lockstep else 't'] >= pending[0][0] - 1e-6:
                acted, fn = pending.pop(0)
                summary['actions'].append((sim_time['paused' if lockstep else 't'], getattr(fn, '__name__', str(fn)),
                                           fn(group, node)))
                for name in set(group.dead()) - stopped_on_purpose:
                    if lockstep and name in participants:   # sim_node stops waiting for it at once
                        left.publish(String(data='/' + name))
                stopped_on_purpose |= set(group.dead())
            if lockstep and acted is not None:   # sim time holds here until the actions have taken effect
                settle_action()
                resume.publish(Float64(data=float(acted)))
            dead = {n: c for n, c in group.dead().items() if n not in stopped_on_purpose}
            if dead and 'sim_node' not in dead:
                raise RuntimeError(f'a node died mid-flight: {dead}')
            if 'sim_node' in dead:
                if dead['sim_node'] != 0:
                    raise RuntimeError(f'sim_node exited with status {dead["sim_node"]}: '
                                       f'{group.log_text("sim_node")[-3000:]}')
                break
            if progress and sim_time['t'] - last_print >= 1.0:
                last_print = sim_time['t']
                done = min(1.0, sim_time['t'] / duration_s)
                bar = '#' * int(30 * done) + '.' * (30 - int(30 * done))
                print(f'\r  flying [{bar}] {sim_time["t"]:5.1f}/{duration_s:.1f} s sim time', end='', flush=True)
        summary['wall_s'] = time.monotonic() - wall_start
        summary['sim_s'] = sim_time['t']
        # Let the last detections and gripper states arrive (in lock-step they are in: the sim is paused at the end).
        end = time.monotonic() + (0.3 if lockstep else 1.0)
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        if progress:
            print()
    finally:
        summary['exit_codes'] = group.stop_all()
        executor.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
    recorded = merge_bags([sim_bag, onboard_bag], bag_path)
    data = read_bag(bag_path)
    summary['messages_recorded'] = {topic: len(arrays) for topic, arrays in data.items()}
    summary['messages'] = message_accounting(group, FLIGHT_RECORD_TOPICS, recorded)
    tl = build_timeline(data)
    ok, why = handover_verdict(tl)
    summary.update(ok=ok, verdict=why, timeline=format_timeline(tl),
                   releases_s=tl.releases_s, confirmed=[(t, c.label) for t, c in tl.confirmed],
                   pull_latency_s=[tl.detection_latency_s(s) for s in tl.pull_events])
    summary['figure'] = str(plot_flight(data, tl, out_dir / 'flight.png', title=f'{scenario} on {platform}'))
    (out_dir / 'summary.json').write_text(json.dumps({k: v for k, v in summary.items()}, indent=2, default=str))
    return summary


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``demo``."""
    parser = cli.ArgumentParser(prog='demo', description=__doc__)
    parser.add_argument('--platform', default='qdrone_payload', help='config/<platform>.yaml (or a YAML path)')
    parser.add_argument('--scenario', default=DEFAULT_SCENARIO, help='shipped scenario name or YAML path')
    parser.add_argument('--real-time-factor', type=cli.positive_float, default=1.0,
                        help='sim time per wall time (2: twice as fast as real time; the machine must keep up)')
    parser.add_argument('--out', type=Path, default=None, help='output folder (default: out/demo-<UTC time>)')
    parser.add_argument('--lockstep', action='store_true',
                        help='lock-step simulation: sim time waits for the onboard nodes (the outcome does not depend '
                             'on the load; --real-time-factor is then the fastest pace)')
    return parser


def name_error(platform: str, scenario: str | None) -> str | None:
    """Why ``platform`` (no parameter file) or ``scenario`` (does not load) is wrong; None when both are fine."""
    from hdi_detector.sim.config import ConfigError
    from hdi_detector.sim.scenario import load_scenario
    try:
        platform_params_file(platform)
        if scenario is not None:
            load_scenario(scenario)
    except (FileNotFoundError, ConfigError) as exc:
        return str(exc)
    return None


def _last_json(text: str, marker: str) -> list[dict]:
    """Every JSON object that follows ``marker`` on a line of ``text``."""
    found = []
    for line in text.splitlines():
        i = line.find(marker)
        if i >= 0:
            try:
                found.append(json.loads(line[i + len(marker):].strip()))
            except json.JSONDecodeError:
                pass
    return found


def message_accounting(group: ProcessGroup, topics: Sequence[str], recorded: dict[str, int]) -> dict:
    """Per recorded topic: messages the nodes published (their ``published`` lines, every incarnation of a
    restarted node) against the messages in the flight's bag (``recorded``); ``lost`` = published - sent before
    the recorder was matched to the writer (a node's start-up messages, from the DDS sequence numbers) - in the
    bag."""
    published: dict[str, int] = {}
    for name in group.procs:
        if name == 'recorder':
            continue
        for counts in _last_json(group.log_text(name), 'published '):
            for topic, n in counts.items():
                published[topic.lstrip('/')] = published.get(topic.lstrip('/'), 0) + int(n)
    received_lines = _last_json(group.log_text('recorder'), 'received ')
    received = received_lines[-1] if received_lines else {}
    table = {}
    for t in topics:
        got = received.get(t, {})
        row = {'published': published.get(t, 0), 'received': int(recorded.get(t, 0)),
               'before_match': int(got.get('before_match', 0))}
        if row['published'] or row['received']:
            missing = row['published'] - row['received']
            # before_match is read off the DDS sequence numbers (a writer's first message received); it explains
            # missing messages, never more than are missing (a restarted writer's numbers can interleave).
            row['lost'] = missing - min(max(missing, 0), row['before_match'])
            table[t] = row
    return {'per_topic': table, 'lost': sum(max(0, r['lost']) for r in table.values()),
            'recorder_reported': bool(received_lines)}


def main(argv: list[str] | None = None) -> int:
    """Run the demo; exit 0 when the cup was handed over exactly once, within 500 ms of the pull."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if why := name_error(args.platform, args.scenario):
        return cli.report(parser.prog, why)
    out = args.out or Path('out') / f'demo-{datetime.now(timezone.utc):%Y%m%d-%H%M%S}'
    print(f'hdi_detector demo: {args.scenario} on {args.platform}, real-time factor {args.real_time_factor}')
    print('  nodes: sim_node, ax12_sim (pty), estimator_node, feature_node, detector_node, gripper_node')
    try:
        summary = run_flight(out, args.platform, args.scenario, args.real_time_factor, lockstep=args.lockstep)
    except RuntimeError as err:
        print(f'\ndemo FAILED to run: {err}\n  logs: {out / "logs"}', file=sys.stderr)
        return 2
    print('\nTimeline:')
    print(summary['timeline'])
    print(f'\n{"HANDOVER OK" if summary["ok"] else "HANDOVER FAILED"}: {summary["verdict"]}')
    print(f'  bag:    {summary["bag"]}\n  figure: {summary["figure"]}\n  logs:   {summary["logs"]}')
    print(f'  flew {summary["sim_s"]:.1f} s of sim time in {summary["wall_s"]:.1f} s wall time'
          f'{" (lock-step)" if args.lockstep else ""}')
    msgs = summary['messages']
    # What message_accounting did not call lost of a shortfall was sent before the recorder matched.
    early = sum(r['published'] - r['received'] - r['lost'] for r in msgs['per_topic'].values())
    print(f'  recorder: {sum(r["received"] for r in msgs["per_topic"].values())} messages received of '
          f'{sum(r["published"] for r in msgs["per_topic"].values())} published, {msgs["lost"]} lost'
          + (f' ({early} published before the recorder matched)' if early else '')
          + ''.join(f'\n    {t}: {r["received"]}/{r["published"]}' for t, r in msgs['per_topic'].items() if r['lost']))
    return 0 if summary['ok'] else 1


if __name__ == '__main__':
    sys.exit(main())
