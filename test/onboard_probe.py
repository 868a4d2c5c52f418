"""Start the onboard nodes one by one as real processes (DDS on loopback) and observe each from outside: the time
from its start to its first published message, its resident memory, and whether torch is loaded in it.

Used by test_onboard_no_torch.py and test/bench/bench_onboard_memory.py. The inputs come from the simulator
(sim_node hovering, the simulated AX-12A on a pseudo-terminal), as in ``bringup --sim``; each node is started
once the previous one publishes, so its first message measures its own start-up, not its upstream's.

Whether torch is loaded is read from the process itself: ``/proc/<pid>/maps`` lists torch's shared library
(``torch/_C`` / ``libtorch``) in any process that imported torch, whatever imported it; with
``import_log=True`` the node also runs under ``PYTHONPROFILEIMPORTTIME=1`` and its log lists every module
it imported.
"""
from __future__ import annotations

import os
import re
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy

from hdi_detector.system.bringup import onboard_specs, sim_specs
from hdi_detector.system.processes import NodeSpec, ProcessGroup

ONBOARD = ('estimator_node', 'feature_node', 'detector_node', 'gripper_node', 'sysid_node', 'mavlink_bridge_node')
MAVLINK_NS = 'mav'  # the bridge's imu/data_raw etc. must not mix with the simulator's
_IMPORT_LINE = re.compile(r'^import time:\s*\d+\s*\|\s*\d+\s*\|\s*(\S+)\s*$')


def _output(name: str) -> tuple[str, type]:
    """The topic and type whose first message marks the node as up."""
    from diagnostic_msgs.msg import DiagnosticArray
    from hdi_detector_msgs.msg import ControllerOverride, Detection, Features, GripperState
    from nav_msgs.msg import Odometry

    return {'estimator_node': ('odom', Odometry), 'feature_node': ('features', Features),
            'detector_node': ('detection', Detection), 'gripper_node': ('gripper/state', GripperState),
            'sysid_node': ('control/override', ControllerOverride),
            'mavlink_bridge_node': ('/diagnostics', DiagnosticArray)}[name]   # global, whatever the namespace


@dataclass
class NodeFigures:
    """What was observed of one node process."""

    name: str
    pid: int
    first_message_s: float | None = None
    """Process start to the first message on its output topic [s] (None: none within the wait)."""
    cpu_to_first_s: float | None = None
    """CPU time (user + system, all threads) the process used up to its first message [s]: about its start-up
    wall time on an idle machine, whatever the load here."""
    rss_mb: float | None = None
    """Resident memory 1 s after the first message (VmRSS) [MB]."""
    peak_rss_mb: float | None = None
    """Highest resident memory of its life so far (VmHWM), read when the run stops [MB]."""
    pss_mb: float | None = None
    """Proportional set size when the run stops [MB]: shared library pages divided among the processes mapping
    them (what the nodes take together is the sum of their PSS; the sum of RSS counts each library once per node)."""
    torch_mapped: bool | None = None
    torch_imports: list[str] = field(default_factory=list)
    exit_code: int | None = None


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _status_mb(pid: int, key: str) -> float | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith(key + ':'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _pss_mb(pid: int) -> float | None:
    try:
        for line in Path(f'/proc/{pid}/smaps_rollup').read_text().splitlines():
            if line.startswith('Pss:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')  # utime, stime


def torch_mapped(pid: int) -> bool | None:
    """True when torch's native library is mapped into the process (None: the process is gone)."""
    try:
        maps = Path(f'/proc/{pid}/maps').read_text()
    except OSError:
        return None
    return '/torch/_C' in maps or 'libtorch' in maps


def torch_imports(log_text: str) -> list[str]:
    """Modules named torch or torch.* in a ``-X importtime`` log."""
    mods = (m.group(1) for m in map(_IMPORT_LINE.match, log_text.splitlines()) if m)
    return [m for m in mods if m == 'torch' or m.startswith('torch.')]


class OnboardRun:
    """The simulator plus onboard nodes started one at a time; a monitor node records their first messages."""

    def __init__(self, log_dir: Path, domain_id: int, platform: str = 'qdrone',
                 params: dict[str, dict[str, object]] | None = None, env: dict[str, str] | None = None,
                 import_log: bool = False) -> None:
        self.group = ProcessGroup(log_dir, domain_id)
        self.group.env.update(env or {})
        self.platform, self.params, self.import_log = platform, params or {}, import_log
        self.figures: dict[str, NodeFigures] = {}
        self._first: dict[str, float] = {}
        self._ctx = rclpy.context.Context()
        rclpy.init(context=self._ctx, domain_id=domain_id)
        self.node = rclpy.create_node('onboard_probe', context=self._ctx,
                                      parameter_overrides=[Parameter('use_sim_time', value=True)])
        self._executor = SingleThreadedExecutor(context=self._ctx)
        self._executor.add_node(self.node)
        self._spinning = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        self.sysid_replies: list[str] = []
        self.sysid_results: list = []

    def _spin(self) -> None:
        while self._spinning and self._ctx.ok():
            self._executor.spin_once(timeout_sec=0.02)

    def start_feed(self) -> None:
        """The simulated vehicle: the AX-12A on a pseudo-terminal and sim_node hovering (no waiting)."""
        link = self.group.log_dir / 'ax12'
        for spec in sim_specs(self.platform, 'hover', 1.0, link, subscribers={}):
            self.group.start(spec)
        self.params.setdefault('gripper_node', {}).setdefault('port', str(link))
        # An identification is a maintenance operation: the vehicle config locks sysid/start (issue 20).
        self.params.setdefault('sysid_node', {}).setdefault('services_locked', False)

    def _spec(self, name: str) -> NodeSpec:
        spec = onboard_specs(self.platform, True, {name: self.params.get(name, {})}, nodes=(name,))[0]
        if name == 'mavlink_bridge_node':
            spec.params.setdefault('connection', f'udpin:127.0.0.1:{_free_udp_port()}')
            spec.extra_args += ['--ros-args', '-r', f'__ns:=/{MAVLINK_NS}']
        return spec

    def start(self, name: str, wait_s: float = 60.0) -> NodeFigures:
        """Start one node and wait (up to ``wait_s``) for its first message; then its RSS one second later."""
        topic, msg_type = _output(name)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)  # matches reliable publishers too
        def first(m, n=name) -> None:
            # /diagnostics is shared by every node: count only the bridge's own status as its first message
            if topic != '/diagnostics' or any(s.name.startswith(n) for s in m.status):
                self._first.setdefault(n, time.monotonic())
        self.node.create_subscription(msg_type, topic, first, qos)
        spec = self._spec(name)
        if self.import_log:
            self.group.env['PYTHONPROFILEIMPORTTIME'] = '1'
        t0 = time.monotonic()
        proc = self.group.start(spec)
        self.group.env.pop('PYTHONPROFILEIMPORTTIME', None)
        fig = NodeFigures(name, proc.pid)
        self.figures[name] = fig
        if name == 'sysid_node':
            self._trigger_sysid(proc, t0 + wait_s)
        deadline = t0 + wait_s
        while name not in self._first and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.005)
        if name in self._first:
            fig.cpu_to_first_s = _cpu_s(proc.pid)
            fig.first_message_s = self._first[name] - t0
            time.sleep(1.0)
            fig.rss_mb = _status_mb(proc.pid, 'VmRSS')
        fig.torch_mapped = torch_mapped(proc.pid)
        return fig

    def _trigger_sysid(self, proc, deadline: float) -> None:
        """Ask for an identification run until one starts (its first control/override is the node's output)."""
        from hdi_detector_msgs.msg import SystemIdentification
        from rclpy.qos import DurabilityPolicy
        from std_srvs.srv import Trigger

        self.node.create_subscription(SystemIdentification, 'sysid/result', self.sysid_results.append, QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        client = self.node.create_client(Trigger, 'sysid/start')

        def ask() -> None:
            while time.monotonic() < deadline and proc.poll() is None and 'sysid_node' not in self._first:
                if client.wait_for_service(timeout_sec=0.1):
                    fut = client.call_async(Trigger.Request())
                    end = time.monotonic() + 2.0
                    while not fut.done() and time.monotonic() < end:
                        time.sleep(0.01)
                    if fut.done():
                        self.sysid_replies.append(fut.result().message)
                        if fut.result().success:
                            return
                    time.sleep(0.3)
        threading.Thread(target=ask, daemon=True).start()

    def wait_sysid_result(self, wait_s: float) -> bool:
        """Wait for the identification's result (it runs the DNN-MRFT classifier)."""
        deadline = time.monotonic() + wait_s
        while not self.sysid_results and time.monotonic() < deadline:
            time.sleep(0.05)
        return bool(self.sysid_results)

    def stop(self) -> dict[str, NodeFigures]:
        """Read the peak RSS and torch mapping of every node, stop everything, parse the import logs."""
        for fig in self.figures.values():
            fig.peak_rss_mb = _status_mb(fig.pid, 'VmHWM')
            fig.pss_mb = _pss_mb(fig.pid)
            mapped = torch_mapped(fig.pid)
            fig.torch_mapped = mapped if mapped is not None else fig.torch_mapped
        codes = self.group.stop_all()
        for fig in self.figures.values():
            fig.exit_code = codes.get(fig.name)
            if self.import_log:
                fig.torch_imports = torch_imports(self.group.log_text(fig.name))
        self._spinning = False
        self._thread.join(timeout=2.0)
        self._executor.shutdown()
        self.node.destroy_node()
        self._ctx.try_shutdown()
        return self.figures

    def log_text(self, name: str) -> str:
        """A node's log so far."""
        return self.group.log_text(name)


def bench_domain() -> int:
    """The DDS domain of a benchmark run (DDS on loopback from here on): HDI_BENCH_DOMAIN_ID, or one no test
    session or other benchmark holds (the tests' flock, test/conftest.py). ros_env allows 0..101 only."""
    from hdi_detector.ros_env import enforce_loopback
    enforce_loopback()
    if 'HDI_BENCH_DOMAIN_ID' in os.environ:
        return int(os.environ['HDI_BENCH_DOMAIN_ID'])
    from conftest import TEST_DOMAIN_ID
    return TEST_DOMAIN_ID


def pythonpath_env(tree: Path | str) -> dict[str, str]:
    """Environment that runs the nodes from another source tree (e.g. the code before a change)."""
    return {'PYTHONPATH': os.pathsep.join([str(tree), *filter(None, [os.environ.get('PYTHONPATH', '')])])}
