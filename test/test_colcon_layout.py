"""The ament layout is real: colcon builds both packages into a fresh workspace and the installed
``lib/hdi_detector/<executable>`` (exactly what ``ros2 run`` executes) runs against the colcon install."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from hdi_detector.rosio import bag as bag_io
from hdi_detector.rosio.stamps import stamp_ns

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
IGNORE = shutil.ignore_patterns('.venv', '.git', 'build', 'install', 'log', '__pycache__', '*.egg-info',
                                '.pytest_cache', 'bags', 'out')


def sourced_env(setup_bash: Path, base: dict[str, str]) -> dict[str, str]:
    """The environment after `source install/setup.bash`, as a user's shell would have it."""
    out = subprocess.run(['bash', '-c', f'source "{setup_bash}" && env -0'], env=base,
                         capture_output=True, check=True).stdout
    return dict(item.split('=', 1) for item in out.decode().split('\0') if '=' in item)


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'hdi_detector'
    shutil.copytree(REPO, src, ignore=IGNORE)
    env = dict(os.environ)
    env['PATH'] = f'{VENV_BIN}{os.pathsep}{env.get("PATH", "")}'
    env['AMENT_PREFIX_PATH'] = sys.prefix
    env['CMAKE_PREFIX_PATH'] = sys.prefix
    # colcon does not descend into a package's subfolders: name both packages' folders.
    proc = subprocess.run([str(VENV_BIN / 'colcon'), 'build', '--base-paths', str(src), str(src / 'msg_defs'),
                           '--cmake-args', f'-DPython3_EXECUTABLE={sys.executable}', '-DBUILD_TESTING=OFF'],
                          cwd=ws, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    assert 'Summary: 2 packages finished' in proc.stdout, proc.stdout
    return ws / 'install'


def test_installed_layout(colcon_install: Path):
    lib = colcon_install / 'hdi_detector' / 'lib' / 'hdi_detector'
    for exe in ('sim_node', 'estimator_node', 'feature_node', 'detector_node', 'gripper_node',
                'sysid_node', 'mavlink_bridge_node', 'bag_player'):
        assert os.access(lib / exe, os.X_OK), f'missing executable {exe}'
    share = colcon_install / 'hdi_detector' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'hdi_detector').exists()
    assert (share / 'hdi_detector' / 'package.xml').exists()
    assert (share / 'hdi_detector' / 'launch' / 'hdi_bringup.launch.py').exists()   # what `ros2 launch` finds
    assert (share / 'hdi_detector' / 'config' / 'qdrone.yaml').exists()
    assert (colcon_install / 'hdi_detector_msgs' / 'share' / 'hdi_detector_msgs' / 'msg' / 'Detection.msg').exists()


def test_installed_executable_runs_from_colcon_install(colcon_install: Path, tmp_path: Path, ros_env, rclpy_context):
    env = sourced_env(colcon_install / 'setup.bash', ros_env)
    where = subprocess.run([sys.executable, '-c', 'import hdi_detector, hdi_detector_msgs; '
                            'print(hdi_detector.__file__); print(hdi_detector_msgs.__file__)'],
                           env=env, cwd=tmp_path, capture_output=True, text=True, check=True).stdout.split()
    assert all(str(colcon_install) in p for p in where), where

    from hdi_detector_msgs.msg import Detection
    bag = tmp_path / 'detections'
    store = bag_io.typestore()
    with bag_io.BagWriter(bag) as writer:
        for k in range(20):
            msg = store.types['hdi_detector_msgs/msg/Detection'](
                header=bag_io.header_msg(1.0 + 0.01 * k), interaction=2, interaction_name='twist',
                class_names=['none', 'twist'], probabilities=bag_io.np.array([0.5, 0.5], dtype='float32'),
                consecutive_steps=k + 1, confirmation_steps=3, confirmed=k >= 2, model_id='m')
            writer.write('/detection', 'hdi_detector_msgs/msg/Detection', msg, stamp_ns(1.0 + 0.01 * k))

    node = rclpy.create_node('colcon_listener', context=rclpy_context)
    got: list[Detection] = []
    node.create_subscription(Detection, 'detection', got.append, 100)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    exe = colcon_install / 'hdi_detector' / 'lib' / 'hdi_detector' / 'bag_player'
    proc = subprocess.Popen([str(exe), '--ros-args', '-p', f'bag:={bag}', '-p', 'rate:=5.0',
                             '-p', 'start_delay_s:=1.5',
                             # Not a fixed delay alone: under load discovery took longer than 1.5 s (none received).
                             '-p', "wait_for_subscribers:=['detection']"], env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30
        while len(got) < 20 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        out = proc.communicate(timeout=30)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
        executor.shutdown()
        node.destroy_node()
    assert proc.returncode == 0, out
    assert [m.consecutive_steps for m in got] == list(range(1, 21)), out
    assert 'played 20 messages' in out
