"""The launch file agrees with the bring-up it mirrors (``launch`` and ``launch_ros`` are not on this machine's
package index, so the file is read as source here; on a Jazzy install ``ros2 launch`` runs it)."""
from __future__ import annotations

import ast
from importlib.metadata import distribution

from conftest import REPO_ROOT
from hdi_detector.system import bringup

LAUNCH = REPO_ROOT / 'launch' / 'hdi_bringup.launch.py'


def _module() -> ast.Module:
    return ast.parse(LAUNCH.read_text(), filename=str(LAUNCH))


def _constants(tree: ast.Module) -> dict[str, object]:
    out = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            try:
                out[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                pass
    return out


def _calls(tree: ast.Module, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, 'id', None) == name]


def _console_scripts() -> set[str]:
    # What setup.py installs (as lib/hdi_detector/<name> under colcon: test_colcon_layout.py checks those run).
    return {ep.name for ep in distribution('hdi_detector').entry_points if ep.group == 'console_scripts'}


def test_launch_nodes_are_the_bringup_nodes_and_installed_executables():
    tree = _module()
    consts = _constants(tree)
    assert tuple(consts['ONBOARD_NODES']) == bringup.ONBOARD_NODES
    assert tuple(consts['DETECTION_CHAIN']) == bringup.DETECTION_CHAIN
    assert set(consts['SIM_WAITS_FOR']) == set(bringup.SENSOR_SUBSCRIBERS)
    scripts = _console_scripts()
    literal_executables = {kw.value.value for call in _calls(tree, 'Node') for kw in call.keywords
                           if kw.arg == 'executable' and isinstance(kw.value, ast.Constant)}
    assert literal_executables == {'sysid_node', 'sim_node'}
    for exe in set(consts['ONBOARD_NODES']) | literal_executables:
        assert exe in scripts, f'{exe} is launched but setup.py installs no such executable'
    for call in _calls(tree, 'Node'):
        assert {kw.arg for kw in call.keywords} >= {'package', 'executable', 'name', 'parameters'}


def test_launch_arguments_and_their_defaults():
    tree = _module()
    declared = {}
    for call in _calls(tree, 'DeclareLaunchArgument'):
        default = next((kw.value.value for kw in call.keywords if kw.arg == 'default_value'), None)
        declared[call.args[0].value] = default
    used = {call.args[0].value for call in _calls(tree, 'LaunchConfiguration')}
    assert used == set(declared), f'used {used}, declared {set(declared)}'
    assert declared == {'platform': 'qdrone', 'use_sim_time': 'false', 'sim': 'false', 'scenario': 'hover',
                        'sysid': 'false', 'fifo_priority': '0'}
    assert bringup.platform_params_file(declared['platform']).exists()


def test_fifo_prefix_expression_matches_bringup():
    """The PythonExpression the launch file builds for the chain's prefix, evaluated as launch would."""
    tree = _module()
    expr = next(call for call in _calls(tree, 'PythonExpression')
                if any(isinstance(e, ast.Constant) and 'chrt' in str(e.value) for e in call.args[0].elts))
    parts = expr.args[0].elts

    def evaluate(priority: str) -> str:
        text = ''.join(priority if isinstance(p, ast.Name) else p.value for p in parts)
        return eval(text, {})  # what launch's PythonExpression does with the substituted text

    assert evaluate('0') == ''
    assert evaluate('50').split() == ['chrt', '-f', '50']   # bringup.fifo_prefix(50), where it is allowed
