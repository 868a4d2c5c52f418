"""The one ``main()`` shape of every node: ``rclpy.init()``, build, spin, ``destroy_node()``, ``try_shutdown()``.

Each node's ``main`` names what differs: which errors mean a bad configuration at start-up (and the exit
status), which errors while running end the node with a status of their own, how it spins, and the summary
line it logs on the way out. Ctrl-C, SIGTERM (ExternalShutdownException, or an rclpy error raised because the
context was shut down under a wait) and ``SystemExit(0)`` raised in a callback (sim_node's ``stop_at_end``) end
it normally with status 0, with the summary line and the messages published per topic (``published {json}``,
what the recorder's received counts are checked against).

Every node answers ``--help`` (before ``--ros-args``): its description and its parameters (type, default,
range, description), then exit 0. Every node takes part in a lock-step simulation with ``-p lockstep:=true``
(:mod:`hdi_detector.nodes.lockstep`).
"""
from __future__ import annotations

import json
import signal
import sys
import threading
from collections.abc import Callable, Mapping, Sequence
from typing import TypeVar

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from hdi_detector.nodes import lockstep
from hdi_detector.nodes.lockstep import Participant

N = TypeVar('N', bound=Node)
EXIT_BAD_PARAMETERS = 2  # every node: a start parameter of the wrong type or outside its range
Errors = type[BaseException] | tuple[type[BaseException], ...]
HELP_FLAGS = ('-h', '--help')
_TYPE_NAMES = {1: 'bool', 2: 'int', 3: 'double', 4: 'string', 5: 'byte[]', 6: 'bool[]', 7: 'int[]', 8: 'double[]',
               9: 'string[]'}


def _report(name: str, what: str, exc: BaseException) -> None:
    # The ROS logger reaches the console and the log files; the node name leads the text too, so a user who
    # started several nodes from one shell can tell which one refused.
    rclpy.logging.get_logger(name).fatal(f'{name}: {what}: {exc}')


def wants_help(args: Sequence[str] | None) -> bool:
    """``-h`` / ``--help`` among the arguments before ``--ros-args``."""
    argv = list(sys.argv[1:] if args is None else args)
    if '--ros-args' in argv:
        argv = argv[:argv.index('--ros-args')]
    return any(a in HELP_FLAGS for a in argv)


def describe_parameters(node: Node) -> str:
    """One paragraph per declared parameter: name, type, default, range, read-only, description."""
    lines = []
    names = sorted(n for n in node._parameters if n != 'use_sim_time')  # rclpy has no public list
    for name, d in zip(names, node.describe_parameters(names)):
        value = node.get_parameter(name).value
        extra = []
        if d.floating_point_range:
            r = d.floating_point_range[0]
            extra.append(f'range [{r.from_value:g}, {r.to_value:g}]')
        if d.integer_range:
            r = d.integer_range[0]
            extra.append(f'range [{r.from_value}, {r.to_value}]')
        if d.additional_constraints:
            extra.append(d.additional_constraints)
        if d.read_only:
            extra.append('read-only')
        kind = _TYPE_NAMES.get(d.type, 'any')
        shown = list(value) if isinstance(value, (list, tuple)) or hasattr(value, 'tolist') else value
        lines.append(f'  {name} ({kind}, default {shown!r}{", " + ", ".join(extra) if extra else ""})')
        if d.description:
            lines.append(f'      {d.description}')
    return '\n'.join(lines)


def _print_help(name: str, make: Callable[[], N], node: N) -> None:
    module = sys.modules.get(getattr(make, '__module__', ''), None)
    doc = (getattr(module, '__doc__', None) or '').strip()
    print(f'usage: {name} [--help] [--ros-args -p NAME:=VALUE ... --params-file FILE]\n')
    if doc:
        print(doc + '\n')
    print('parameters (as declared by this build; set with -p NAME:=VALUE):')
    print(describe_parameters(node))
    print('  use_sim_time (bool, default False)\n      Use /clock (simulation or bag replay) instead of the wall clock')


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
SPIN_TIMEOUT_S = 0.1   # the longest an executor waits before it looks at the shutdown flag again


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _on_signal(signum: int, frame: object) -> None:
    # From a thread: this handler runs in the main thread between two bytecodes, maybe inside Context.ok(),
    # which holds the context's (non-reentrant) lock that shutting down takes too (seen: sysid_node hung on
    # SIGTERM). The thread shuts down as soon as the main thread lets go of it; the loops then see it.
    threading.Thread(target=rclpy.try_shutdown, name='shutdown', daemon=True).start()


def spin_until_shutdown(node: Node) -> None:
    """rclpy.spin with a bounded wait, so the shutdown a signal handler requested is seen within SPIN_TIMEOUT_S
    (rclpy.spin waits without a timeout; with no callbacks due it would never look)."""
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while node.context.ok():
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
    finally:
        executor.remove_node(node)
        executor.shutdown()


def run_node(name: str, make: Callable[[], N], *, args: Sequence[str] | None = None,
             spin: Callable[[N], None] = rclpy.spin,
             start_errors: Errors = (), start_exit: int = 1, start_what: str = 'cannot start',
             run_errors: Mapping[Errors, tuple[int, str]] | None = None,
             summary: Callable[[N], str] | None = None) -> int:
    """Run one node process and return its exit status.

    ``make`` builds the node (after ``rclpy.init``); rclpy's ParameterException there (a parameter of the
    wrong type or outside its range) that ``start_errors`` does not name is logged as
    ``'<name>: bad parameters: ...'`` and exits with EXIT_BAD_PARAMETERS (2); an exception of ``start_errors`` raised there is
    logged as ``'<name>: <start_what>: <error>'`` and exits with ``start_exit``. ``run_errors`` maps
    exception types raised while spinning to ``(exit status, what)``. ``summary(node)``, when given, is
    logged once on the way out (counters, rejections), also after Ctrl-C, followed by the messages the node
    published per topic. With ``--help`` the node is built only to list its parameters.
    """
    help_mode = wants_help(args)
    lockstep.install_publication_counter()
    lockstep.reset_publication_counts()
    # Our own SIGINT/SIGTERM handlers: they shut the context down, which ends every receive loop at its next turn
    # (all of them wait with a timeout). rclpy's handler raises KeyboardInterrupt wherever the main thread happens
    # to be, which inside a pybind11 call (take_message) surfaces as "RuntimeError: Unable to convert call
    # argument" with a traceback (seen in 1 of 7 SIGINTs to estimator_node).
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    previous = {sig: signal.signal(sig, _on_signal) for sig in STOP_SIGNALS} if _main_thread() else {}
    node: N | None = None
    participant: Participant | None = None
    code = 0
    try:
        try:
            node = make()
        except start_errors as exc:  # type: ignore[misc]
            _report(name, start_what, exc)
            return start_exit
        except ParameterException as exc:  # any other wrong type or range at start-up: one line, exit 2
            _report(name, 'bad parameters', exc)
            return EXIT_BAD_PARAMETERS
        except Exception:
            if rclpy.ok():
                raise
            # Ctrl-C / SIGTERM while the node was being built: rclpy refuses every entity after the shutdown.
            rclpy.logging.get_logger(name).info(f'{name}: stopped during start-up')
            return 0
        participant = Participant(node, publish_acks=False if help_mode else None)   # declares 'lockstep'
        if help_mode:
            _print_help(name, make, node)
            return 0
        node.lockstep_participant = participant  # type: ignore[attr-defined]
        if spin is rclpy.spin:
            spin = (lambda n: lockstep.spin_acking(n, participant)) if participant.enabled else spin_until_shutdown
        try:
            spin(node)
        except tuple(run_errors or {}) as exc:  # type: ignore[misc]
            code, what = next(v for k, v in (run_errors or {}).items() if isinstance(exc, k))
            _report(name, what, exc)
        except Exception:
            if node.context.ok():
                raise
            # Shut down (Ctrl-C, SIGTERM) under a wait or a publish: rclpy raises RCLError / InvalidHandle then.
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SystemExit as exc:
        if exc.code not in (None, 0):
            code = exc.code if isinstance(exc.code, int) else 1
            if not isinstance(exc.code, int):
                _report(name, 'stopped', exc)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if node is not None:
            log = rclpy.logging.get_logger(name)
            if summary is not None and not help_mode:
                # A plain logger: after Ctrl-C the context is gone, and the node's rosout publisher with it.
                log.info(summary(node))
            if not help_mode:
                log.info(f'published {json.dumps(lockstep.published_counts(), sort_keys=True)}')
            node.destroy_node()
        rclpy.try_shutdown()
    return code
