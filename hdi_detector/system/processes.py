"""Start and stop the project's nodes as separate processes, the way ``ros2 run`` would.

Every child gets the loopback-only DDS environment. Each node's output goes to a log file of its
own, so a failing node can be diagnosed after the run.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from hdi_detector.ros_env import discovery_env


def executable(name: str) -> str:
    """Path of an installed console script (venv bin or colcon ``lib/hdi_detector``)."""
    candidates = [Path(sys.executable).parent / name]
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / 'lib' / 'hdi_detector' / name)
    for c in candidates:
        if c.exists() and os.access(c, os.X_OK):
            return str(c)
    raise FileNotFoundError(f'executable {name!r} not found in {[str(c) for c in candidates]}')


def _param_arg(name: str, value: object) -> str:
    if isinstance(value, bool):
        text = 'true' if value else 'false'
    elif isinstance(value, (list, tuple)):
        # Strings in a list are YAML-quoted: 'imu/data_raw:2' or 'true' would not parse as strings otherwise.
        text = '[' + ','.join("'" + v.replace("'", "''") + "'" if isinstance(v, str) else _param_text(v)
                              for v in value) + ']'
    else:
        text = _param_text(value)
    return f'{name}:={text}'


def _param_text(value: object) -> str:
    if isinstance(value, str):
        return value if value else "''"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def qualified_namespace(namespace: str) -> str:
    """``namespace`` as an absolute ROS namespace ('uav1' -> '/uav1', '' -> '/'); ValueError when it is not a
    valid one (letters, digits, '_' and '/', no '//', a token not starting with a digit)."""
    ns = '/' + namespace.strip('/')
    tokens = ns.strip('/').split('/') if ns != '/' else []
    for token in tokens:
        if not token or not (token[0].isalpha() or token[0] == '_') or not all(c.isalnum() or c == '_' for c in token):
            raise ValueError(f'not a valid ROS namespace: {namespace!r}')
    return ns


def qualified_node_name(namespace: str, name: str) -> str:
    """The fully qualified name of node ``name`` in ``namespace`` ('/uav1/detector_node', '/detector_node')."""
    ns = qualified_namespace(namespace)
    return f'{ns.rstrip("/")}/{name}'


@dataclass
class NodeSpec:
    """One process to start: an executable with ROS parameters (files first, then overrides)."""

    name: str
    executable: str
    params: dict[str, object] = field(default_factory=dict)
    params_files: list[Path] = field(default_factory=list)
    extra_args: list[str] = field(default_factory=list)
    ros_args: bool = True
    prefix: list[str] = field(default_factory=list)
    """Command prefix, as launch_ros Node's ``prefix`` (e.g. ``['chrt', '-f', '50']`` for SCHED_FIFO)."""
    namespace: str = ''
    """ROS namespace of the node ('' = the root), as launch_ros's PushRosNamespace."""
    log_level: str = ''
    """``--log-level`` of the node ('' = rcl's default, info)."""

    def argv(self) -> list[str]:
        """The command line."""
        argv = [*self.prefix, executable(self.executable), *self.extra_args]
        if self.ros_args:
            argv += ['--ros-args']
            if self.namespace:
                argv += ['-r', f'__ns:={qualified_namespace(self.namespace)}']
            if self.log_level:
                argv += ['--log-level', self.log_level]
            for f in self.params_files:
                argv += ['--params-file', str(f)]
            for k, v in self.params.items():
                argv += ['-p', _param_arg(k, v)]
        return argv


class ProcessGroup:
    """A set of node processes; stopped together (SIGINT, then SIGKILL after a grace period)."""

    def __init__(self, log_dir: Path, domain_id: int | None = None, discovery_range: str = 'LOCALHOST') -> None:
        """Processes log to ``log_dir``; ``discovery_range`` is every process's ROS_AUTOMATIC_DISCOVERY_RANGE
        (LOCALHOST unless the user chose otherwise: the tests and the demo never do)."""
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = discovery_env(discovery_range, domain_id)
        self.procs: dict[str, subprocess.Popen] = {}
        self.specs: dict[str, NodeSpec] = {}
        self._logs: dict[str, object] = {}

    def start(self, spec: NodeSpec) -> subprocess.Popen:
        """Start one process; its stdout and stderr go to ``<log_dir>/<name>.log``."""
        if spec.name in self.procs and self.procs[spec.name].poll() is None:
            raise RuntimeError(f'{spec.name} is already running')
        log = open(self.log_dir / f'{spec.name}.log', 'ab')
        self._logs[spec.name] = log
        proc = subprocess.Popen(spec.argv(), env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        self.procs[spec.name] = proc
        self.specs[spec.name] = spec
        return proc

    def restart(self, name: str) -> subprocess.Popen:
        """Start a stopped (or crashed) process again with its original spec."""
        self.stop(name)
        return self.start(self.specs[name])

    def log_text(self, name: str) -> str:
        """What the process has written so far."""
        path = self.log_dir / f'{name}.log'
        return path.read_text(errors='replace') if path.exists() else ''

    def dead(self) -> dict[str, int]:
        """Processes that have exited, with their return codes."""
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def stop(self, name: str, grace_s: float = 5.0) -> int | None:
        """SIGINT one process (as Ctrl-C would), SIGKILL if it has not exited after ``grace_s``."""
        proc = self.procs.get(name)
        if proc is None:
            return None
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            try:
                proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=5.0)
        log = self._logs.pop(name, None)
        if log is not None:
            log.close()
        return proc.returncode

    def stop_all(self, grace_s: float = 5.0) -> dict[str, int | None]:
        """Stop every process, the last started first."""
        return {name: self.stop(name, grace_s) for name in reversed(list(self.procs))}

    def __enter__(self) -> 'ProcessGroup':
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


def wait_for(predicate, timeout_s: float, poll_s: float = 0.05) -> bool:
    """Poll ``predicate()`` until true or ``timeout_s`` passes (wall time)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return bool(predicate())
