"""Clear one-line errors for the smaller bad inputs of issue 20 (no tracebacks)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from hdi_detector.rosio.bag import BagError
from hdi_detector.system.playback import message_class


def test_bag_player_imports_only_ros_interface_packages() -> None:
    assert message_class('sensor_msgs/msg/Imu').__name__ == 'Imu'
    before = set(sys.modules)
    for bad, why in (('antigravity/msg/Fly', 'not an installed ROS interface package'),
                     ('hdi_detector/msg/Anything', 'not an installed ROS interface package'),
                     ('hdi_detector.nodes.gripper_node/msg/X', 'not a ROS message type name'),
                     ('os/srv/Path', 'not a ROS message type name'), ('sensor_msgs/msg/NoSuchType', 'not available'),
                     ('', 'not a ROS message type name')):
        with pytest.raises(BagError, match=why):
            message_class(bad)
    assert not {'antigravity', 'hdi_detector.nodes.gripper_node'} & (set(sys.modules) - before)


@pytest.mark.parametrize('module, param', [('gripper_node', 'hold_time_s:=abc'), ('detector_node', 'max_gap_s:=abc'),
                                           ('sim_node', 'seed:=abc'), ('gripper_node', 'confirmation_steps:=-1')])
def test_wrong_type_start_parameters_exit_2(ros_env, module: str, param: str) -> None:
    done = subprocess.run([sys.executable, '-m', f'hdi_detector.nodes.{module}', '--ros-args', '-p', param,
                           '-p', 'backend:=none'], env=ros_env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert f'{module}: bad parameters:' in done.stderr and 'Traceback' not in done.stderr
    assert param.split(':=')[0] in done.stderr


@pytest.fixture(scope='module')
def flight_bag(tmp_path_factory):
    from hdi_detector.sim import run_scenario, write_flight_bag

    data = {'name': 'short_hover', 'platform': 'qdrone', 'duration_s': 1.5,
            'setpoints': [{'t_s': 0.0, 'position_m': [0.0, 0.0, 1.0], 'yaw_rad': 0.0}], 'events': []}
    path = tmp_path_factory.mktemp('bad') / 'flight'
    write_flight_bag(run_scenario(data, seed=1), path)
    return path


def _copy_bag(src, dst, keep=lambda m: True, retype=None):
    """Copy a bag's raw messages (``keep`` filters them; ``retype`` maps a topic to another type name)."""
    from hdi_detector.rosio.bag import BagWriter
    from hdi_detector.rosio.bag import iter_messages as iter_bag

    retype = retype or {}
    with BagWriter(dst) as writer:
        for m in iter_bag(src):
            if keep(m):
                writer.write(m.topic.lstrip('/'), retype.get(m.topic.lstrip('/'), m.msgtype), m.data, m.stamp_ns)
    return dst


def test_replay_eval_refuses_unlabelled_wrongly_typed_and_empty_bags(flight_bag, tmp_path, capsys) -> None:
    from hdi_detector.rosio.bag import BagWriter
    from hdi_detector.pipeline import read_streams
    from hdi_detector.rosio.bag import iter_messages as iter_bag
    from hdi_detector.system.replay_eval import main

    unlabelled = _copy_bag(flight_bag, tmp_path / 'unlabelled', keep=lambda m: 'ground_truth' not in m.topic)
    assert main([str(unlabelled)]) == 2
    assert 'no ground_truth/interaction topic' in capsys.readouterr().err

    # IMU recorded as another type (the mocap's bytes, a valid PoseStamped): a clear error, not a KeyError.
    wrong = tmp_path / 'wrong'
    with BagWriter(wrong) as writer:
        for m in iter_bag(flight_bag):
            topic = m.topic.lstrip('/')
            if topic == 'mocap/pose':
                writer.write('imu/data_raw', 'geometry_msgs/msg/PoseStamped', m.data, m.stamp_ns)
            if topic != 'imu/data_raw':
                writer.write(topic, m.msgtype, m.data, m.stamp_ns)
    with pytest.raises(BagError, match=r'wrong message type on imu/data_raw \(geometry_msgs/msg/PoseStamped'):
        read_streams(wrong)
    assert main([str(wrong)]) == 2 and 'wrong message type' in capsys.readouterr().err

    first: set = set()

    def one_each(m) -> bool:  # one message per topic: no flight to score
        new = m.topic not in first
        first.add(m.topic)
        return new
    empty = _copy_bag(flight_bag, tmp_path / 'empty', keep=one_each)
    assert main([str(empty)]) == 2
    assert 'no flight to score' in capsys.readouterr().err
