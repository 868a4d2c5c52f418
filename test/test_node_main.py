"""run_node: the shared main() of the nodes, its exit statuses and its summary line."""
from __future__ import annotations

import pytest
import rclpy

from hdi_detector.nodes.node_main import run_node


class _Mismatch(RuntimeError):
    pass


def _node():
    return rclpy.create_node('node_main_probe')


def _raise(exc: BaseException):
    def spin(node) -> None:
        raise exc
    return spin


def test_bad_configuration_at_start_is_its_exit_status_and_says_so(capfd):
    def make():
        raise ValueError('beta out of range')

    assert run_node('probe', make, args=[], start_errors=ValueError, start_exit=2, start_what='bad parameters') == 2
    assert 'probe: bad parameters: beta out of range' in capfd.readouterr().err
    assert not rclpy.ok()   # shut down on the way out


def test_end_of_run_paths_and_the_summary(capfd):
    summaries = []
    assert run_node('probe', _node, args=[], spin=_raise(KeyboardInterrupt()),
                    summary=lambda n: summaries.append(n.get_name()) or 'counters: {}') == 0
    assert summaries == ['node_main_probe'] and 'counters: {}' in capfd.readouterr().err
    assert run_node('probe', _node, args=[], spin=_raise(SystemExit(0))) == 0           # sim_node's stop_at_end
    assert run_node('probe', _node, args=[], spin=_raise(_Mismatch('missing z_error_m')),
                    run_errors={_Mismatch: (3, 'refusing to run')}) == 3
    assert 'probe: refusing to run: missing z_error_m' in capfd.readouterr().err
    assert not rclpy.ok()


def test_unexpected_errors_are_not_swallowed():
    with pytest.raises(ZeroDivisionError):
        run_node('probe', _node, args=[], spin=_raise(ZeroDivisionError()))
    with pytest.raises(SystemExit):
        run_node('probe', _node, args=[], spin=_raise(SystemExit(4)))
    assert not rclpy.ok()
