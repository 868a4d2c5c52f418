"""``bringup``: start the onboard nodes (and, for simulation, the simulator and the simulated servo).

    ros2 run hdi_detector bringup --platform qdrone            # on a vehicle: onboard nodes only
    ros2 run hdi_detector bringup --platform qdrone --sim      # with sim_node and a simulated AX-12A
    ros2 run hdi_detector bringup --platform qdrone --fifo-priority 50   # detection chain under SCHED_FIFO

Each node is its own process, with the platform's parameter file ``config/<platform>.yaml``
(on a real install the launch file ``launch/hdi_bringup.launch.py`` does the same).
The demo and the system tests use this same bring-up.
"""
from __future__ import annotations

import argparse
import os
import resource
import signal
import sys
import time
from pathlib import Path

from hdi_detector import cli
from hdi_detector.ros_env import DISCOVERY_RANGES
from hdi_detector.system.processes import NodeSpec, ProcessGroup, qualified_namespace, qualified_node_name, wait_for

ONBOARD_NODES = ('estimator_node', 'feature_node', 'detector_node', 'gripper_node')
DETECTION_CHAIN = ('estimator_node', 'feature_node', 'detector_node')


def config_dir() -> Path:
    """The parameter-file folder: the source tree's, else the installed share/hdi_detector/config."""
    source = Path(__file__).resolve().parents[2] / 'config'
    if source.is_dir():
        return source
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        candidate = Path(prefix) / 'share' / 'hdi_detector' / 'config'
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError('cannot find the hdi_detector config folder')


def platform_params_file(platform: str) -> Path:
    """``config/<platform>.yaml``, or ``platform`` itself when it is a path to a YAML file."""
    as_path = Path(platform)
    if as_path.suffix in ('.yaml', '.yml') and as_path.exists():
        return as_path
    path = config_dir() / f'{platform}.yaml'
    if not path.exists():
        known = sorted(p.stem for p in config_dir().glob('*.yaml'))
        raise FileNotFoundError(f'no parameter file for platform {platform!r}; known: {known}')
    return path


def fifo_prefix(priority: int) -> list[str]:
    """``chrt -f <priority>`` (SCHED_FIFO) as a command prefix; [] for priority 0. ValueError when the
    priority is out of range or this process may not use it (not root, no CAP_SYS_NICE / rtprio limit)."""
    if priority == 0:
        return []
    lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if not lo <= priority <= hi:
        raise ValueError(f'SCHED_FIFO priority must be in [{lo}, {hi}], got {priority}')
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    if os.geteuid() != 0 and soft < priority:
        raise ValueError(f'SCHED_FIFO priority {priority} needs root or an rtprio limit >= {priority} '
                         f'(now {soft}; see /etc/security/limits.conf)')
    return ['chrt', '-f', str(priority)]


def namespaced_links(namespace: str) -> dict[str, dict[str, object]]:
    """The parameters that name another node by its fully qualified name, for a graph in ``namespace``: the
    gripper trusts only its own chain's detector and estimator, sysid_node sets G on its own feature node."""
    if not namespace.strip('/'):
        return {}
    fq = lambda node: qualified_node_name(namespace, node)  # noqa: E731 - a one-line alias, read as a table
    return {'gripper_node': {'detector_node': fq('detector_node'), 'estimator_node': fq('estimator_node')},
            'sysid_node': {'feature_node': fq('feature_node'), 'vehicle_node': fq('sim_node')}}


def onboard_specs(platform: str, use_sim_time: bool, overrides: dict[str, dict[str, object]] | None = None,
                  nodes: tuple[str, ...] = ONBOARD_NODES, fifo_priority: int = 0, namespace: str = '',
                  log_level: str = '') -> list[NodeSpec]:
    """NodeSpecs of the onboard nodes with the platform's parameter file and per-node overrides;
    ``fifo_priority`` > 0 runs the detection chain under SCHED_FIFO (see ``fifo_prefix``); ``namespace`` puts
    the graph under a ROS namespace (the nodes' links to each other follow it); ``log_level`` is every node's."""
    params_file = platform_params_file(platform)
    overrides = overrides or {}
    links = namespaced_links(namespace)
    prefix = fifo_prefix(fifo_priority)
    specs = []
    for name in nodes:
        params = {'use_sim_time': use_sim_time, **links.get(name, {}), **overrides.get(name, {})}
        specs.append(NodeSpec(name=name, executable=name, params=params, params_files=[params_file],
                              prefix=prefix if name in DETECTION_CHAIN else [], namespace=namespace,
                              log_level=log_level))
    return specs


# The simulator's topics the onboard nodes subscribe to (estimator: IMU, mocap; feature node: motors, setpoint).
SENSOR_SUBSCRIBERS = {'imu/data_raw': 1, 'mocap/pose': 1, 'motor_commands': 1, 'setpoint': 1}


def sim_specs(platform: str, scenario: str, real_time_factor: float, servo_link: Path,
              overrides: dict[str, dict[str, object]] | None = None,
              subscribers: dict[str, int] | None = None) -> list[NodeSpec]:
    """NodeSpecs of the simulated vehicle: sim_node and the simulated AX-12A on a pseudo-terminal.

    sim_node holds sim time at 0 until each topic of ``subscribers`` has that many matched subscribers (default:
    the onboard nodes' sensor inputs, one each), so the flight's first second is not lost to DDS discovery."""
    overrides = overrides or {}
    subscribers = SENSOR_SUBSCRIBERS if subscribers is None else subscribers
    servo = NodeSpec(name='ax12_sim', executable='ax12_sim', ros_args=False,
                     extra_args=['--link', str(servo_link), *overrides.get('ax12_sim_args', [])])
    sim = NodeSpec(name='sim_node', executable='sim_node', params_files=[platform_params_file(platform)],
                   params={'platform': platform, 'scenario': scenario, 'real_time_factor': real_time_factor,
                           'wait_for_subscribers': [f'{t}:{n}' for t, n in subscribers.items()] or [''],
                           **overrides.get('sim_node', {})})
    return [servo, sim]


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``bringup``."""
    parser = cli.ArgumentParser(prog='bringup', description=__doc__)
    parser.add_argument('--platform', default='qdrone', help='config/<platform>.yaml (or a YAML path)')
    parser.add_argument('--sim', action='store_true', help='also start sim_node and the simulated AX-12A')
    parser.add_argument('--scenario', default='hover', help='sim_node scenario (with --sim)')
    parser.add_argument('--real-time-factor', type=cli.positive_float, default=1.0,
                        help='sim time per wall time (with --sim)')
    parser.add_argument('--with-sysid', action='store_true', help='also start sysid_node')
    parser.add_argument('--log-dir', type=Path, default=Path('out/bringup'), help="the nodes' log files")
    parser.add_argument('--fifo-priority', type=int, default=0,
                        help='> 0: run estimator, feature and detector nodes under SCHED_FIFO at this priority '
                             '(chrt -f; root or an rtprio limit): a bounded latency tail on a busy computer')
    parser.add_argument('--with-bridge', action='store_true',
                        help="also start mavlink_bridge_node (its connection from the platform's parameter file, "
                             'default udpin:127.0.0.1:14540)')
    parser.add_argument('--discovery-range', choices=DISCOVERY_RANGES, default='LOCALHOST',
                        help='ROS_AUTOMATIC_DISCOVERY_RANGE of every node (default %(default)s: nothing leaves this '
                             'computer; SUBNET lets a ground station see the topics, and publish to them: '
                             'doc/security.md)')
    parser.add_argument('--namespace', default='', help="ROS namespace of every node (default: none), e.g. uav1")
    parser.add_argument('--log-level', default='', choices=('', 'debug', 'info', 'warn', 'error', 'fatal'),
                        help="every node's log level (default: rcl's, info)")
    parser.add_argument('--respawn', action='store_true',
                        help='restart a node that exits (at most 5 times each, 1 s apart) instead of stopping the '
                             'bring-up (a respawned gripper_node starts as at power-up: it closes on the payload; it never opens '
                             'by itself)')
    return parser


RESPAWN_MAX = 5
RESPAWN_DELAY_S = 1.0


def main(argv: list[str] | None = None) -> int:
    """Start the bring-up and keep it running until Ctrl-C (or until a node dies)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        fifo_prefix(args.fifo_priority)
        platform_params_file(args.platform)
        qualified_namespace(args.namespace)
        if args.sim:
            from hdi_detector.sim.scenario import load_scenario
            load_scenario(args.scenario)
    except (ValueError, FileNotFoundError) as exc:   # ConfigError is a ValueError
        return cli.report(parser.prog, exc)
    nodes = ONBOARD_NODES + (('sysid_node',) if args.with_sysid else ()) + (
        ('mavlink_bridge_node',) if args.with_bridge else ())
    servo_link = args.log_dir.resolve() / 'ax12'
    overrides = {'gripper_node': {'port': str(servo_link)}} if args.sim else {}
    group = ProcessGroup(args.log_dir, discovery_range=args.discovery_range)
    respawns: dict[str, int] = {}
    stop = {'flag': False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(flag=True))
    try:
        specs = (sim_specs(args.platform, args.scenario, args.real_time_factor, servo_link) if args.sim else [])
        for spec in specs:
            spec.namespace, spec.log_level = (args.namespace if spec.ros_args else ''), args.log_level
        for spec in specs + onboard_specs(args.platform, use_sim_time=args.sim, overrides=overrides, nodes=nodes,
                                          fifo_priority=args.fifo_priority, namespace=args.namespace,
                                          log_level=args.log_level):
            group.start(spec)
            if spec.name == 'ax12_sim':
                wait_for(servo_link.exists, 10.0)
        print(f'bringup: started {", ".join(group.procs)}; logs in {args.log_dir}', flush=True)
        while not stop['flag']:
            dead = group.dead()
            if dead and args.respawn and all(respawns.get(n, 0) < RESPAWN_MAX for n in dead):
                time.sleep(RESPAWN_DELAY_S)
                for name in dead:
                    respawns[name] = respawns.get(name, 0) + 1
                    print(f'bringup: {name} exited; respawn {respawns[name]} of {RESPAWN_MAX}', file=sys.stderr)
                    group.restart(name)
                continue
            if dead:
                print(f'bringup: stopped because a process exited: {dead}', file=sys.stderr)
                return 1
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        # A second Ctrl-C while the nodes stop must not leave them running behind a traceback: stop_all
        # SIGKILLs what has not exited after its grace period anyway.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        group.stop_all()
    return 0


if __name__ == '__main__':
    sys.exit(main())
