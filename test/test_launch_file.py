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
    assert literal_executables == {'sysid_node', 'sim_node', 'mavlink_bridge_node'}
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
                        'sysid': 'false', 'bridge': 'false', 'fifo_priority': '0', 'namespace': '',
                        'log_level': 'info', 'respawn': 'false', 'discovery_range': 'LOCALHOST'}
    assert bringup.platform_params_file(declared['platform']).exists()


def test_launch_sets_the_discovery_range_and_the_namespace_like_bringup():
    from hdi_detector.ros_env import DISCOVERY_RANGES
    tree = _module()
    consts = _constants(tree)
    assert tuple(consts['DISCOVERY_RANGES']) == DISCOVERY_RANGES
    env = _calls(tree, 'SetEnvironmentVariable')
    assert len(env) == 1 and env[0].args[0].value == 'ROS_AUTOMATIC_DISCOVERY_RANGE'
    assert env[0].args[1].args[0].value == 'discovery_range'
    # Every node is inside the one namespaced group.
    group = _calls(tree, 'GroupAction')
    assert len(group) == 1 and _calls(group[0], 'PushRosNamespace')
    # The links that name another node follow the namespace, as bringup's do.
    want = {node: {k: v.rsplit('/', 1)[1] for k, v in links.items()}
            for node, links in bringup.namespaced_links('uav1').items()}
    assert consts['NAMESPACED_LINKS'] == want
    expr = next(call for call in _calls(tree, 'PythonExpression')
                if any(isinstance(e, ast.Constant) and "'/'.join" in str(e.value) for e in call.args[0].elts))

    def evaluate(ns: str, node: str) -> str:
        text = ''.join(ns if isinstance(p, ast.Name) and p.id == 'ns' else node if isinstance(p, ast.Name)
                       else p.value for p in expr.args[0].elts)
        return eval(text, {})

    for ns in ('', 'uav1', '/uav1/', 'fleet/uav1'):
        assert evaluate(ns, 'detector_node') == bringup.qualified_node_name(ns, 'detector_node')


def test_bringup_namespace_log_level_and_discovery_range_reach_every_node(tmp_path):
    specs = bringup.onboard_specs('qdrone', use_sim_time=False, namespace='uav1', log_level='debug',
                                  nodes=bringup.ONBOARD_NODES + ('sysid_node',))
    for spec in specs:
        argv = spec.argv()
        assert argv[argv.index('-r') + 1] == '__ns:=/uav1' and argv[argv.index('--log-level') + 1] == 'debug'
    by_name = {s.name: s.params for s in specs}
    assert by_name['gripper_node']['detector_node'] == '/uav1/detector_node'
    assert by_name['gripper_node']['estimator_node'] == '/uav1/estimator_node'
    assert by_name['sysid_node']['feature_node'] == '/uav1/feature_node'
    plain = bringup.onboard_specs('qdrone', use_sim_time=False)
    assert all('-r' not in s.argv() and '--log-level' not in s.argv() for s in plain)
    assert 'detector_node' not in {k for s in plain for k in s.params}   # the node's own default, /detector_node
    from hdi_detector.system.processes import ProcessGroup
    assert ProcessGroup(tmp_path).env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert ProcessGroup(tmp_path, discovery_range='SUBNET').env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    import pytest
    with pytest.raises(ValueError, match='discovery range'):
        ProcessGroup(tmp_path, discovery_range='EVERYWHERE')
    with pytest.raises(ValueError, match='namespace'):
        bringup.qualified_namespace('1uav')
    assert bringup.main(['--namespace', 'bad name']) == 2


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
