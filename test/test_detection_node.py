"""detector_node over real DDS on loopback: Features published here, Detections received from its process."""
from __future__ import annotations

import math
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from hdi_detector.detection import StreamingDetector
from hdi_detector.testing.random_model import random_artifact
from hdi_detector.features.definitions import FEATURE_SETS
from hdi_detector.artifact.pt import load_artifact
from hdi_detector.system.processes import NodeSpec, ProcessGroup

RATE_HZ = 250.0
DT_S = 1.0 / RATE_HZ
NAMES = list(FEATURE_SETS['six_ez'])
WAIT_S = 30.0  # generous: a loaded machine starts torch + rclpy slowly; never a timing assertion


@pytest.fixture(scope='module')
def artifact_path(tmp_path_factory) -> Path:
    return random_artifact(tmp_path_factory.mktemp('node') / 'rand.pt', np.random.default_rng(3),
                           units=16, dense_units=8, feature_rate_hz=RATE_HZ, model_id='node-test-model')


MISMATCH_NS = 'mismatch'  # the second node's topics: mismatch/features, mismatch/detection


@pytest.fixture(scope='module')
def group(tmp_path_factory, artifact_path):
    """Both node processes start at once (start-up, torch + rclpy imports, dominates the time)."""
    # The pytest session's own domain (test/conftest.py), loopback only.
    with ProcessGroup(tmp_path_factory.mktemp('logs'), domain_id=int(os.environ['ROS_DOMAIN_ID'])) as g:
        g.start(NodeSpec('detector', 'detector_node', params={
            'model_path': str(artifact_path), 'confirmation_steps': 3, 'max_gap_s': 0.05, 'use_sim_time': True}))
        g.start(NodeSpec(MISMATCH_NS, 'detector_node', params={'model_path': str(artifact_path)},
                         extra_args=['--ros-args', '-r', f'__ns:=/{MISMATCH_NS}']))
        yield g


class _Peer:
    """Test-side node: publishes Features, collects Detections."""

    def __init__(self, ctx, namespace: str = '') -> None:
        from hdi_detector_msgs.msg import Detection, Features

        self.Features = Features
        self.node = rclpy.create_node('detector_test_peer', context=ctx, namespace=namespace)
        self.pub = self.node.create_publisher(Features, 'features', 10)
        from rosgraph_msgs.msg import Clock
        self.Clock = Clock
        self.clock_pub = self.node.create_publisher(Clock, '/clock', 10)  # the node's sim time
        self.received: list = []
        self.sub = self.node.create_subscription(Detection, 'detection', self.received.append, 100)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)

    def wait(self, cond, proc: subprocess.Popen, wait_s: float = WAIT_S) -> bool:
        deadline = time.monotonic() + wait_s
        while not cond() and time.monotonic() < deadline and proc.poll() is None:
            self.executor.spin_once(timeout_sec=0.02)
        return cond()

    def exchange(self, proc: subprocess.Popen, *args, **kwargs) -> bool:
        """Publish one step and wait for its Detection; resend while discovery may still drop it.

        A resent step that did arrive is rejected by the node as a duplicate stamp, so no Detection doubles.
        """
        want = len(self.received) + 1
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline and proc.poll() is None:
            self.clock(args[0])  # resent too: the node's clock subscription may match after the first one
            self.publish(*args, **kwargs)
            if self.wait(lambda: len(self.received) >= want, proc, wait_s=0.5):
                return True
        return False

    def clock(self, t_s: float) -> None:
        """Publish /clock at ``t_s`` (the node judges stamps against it)."""
        msg = self.Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(round(t_s * 1e9)), 10**9)
        self.clock_pub.publish(msg)

    def publish(self, stamp_s: float, values, names=NAMES, feature_set='six_ez', rate_hz=RATE_HZ) -> None:
        msg = self.Features(feature_set=feature_set, names=list(names), values=[float(v) for v in values],
                            normalisation_g=1.0, feature_rate_hz=rate_hz)
        msg.header.stamp.sec = int(math.floor(stamp_s))
        msg.header.stamp.nanosec = int(round((stamp_s - math.floor(stamp_s)) * 1e9))
        msg.header.frame_id = 'base_link'
        self.pub.publish(msg)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def test_node_publishes_a_detection_for_every_accepted_step(rclpy_context, group, artifact_path):
    proc = group.procs['detector']
    peer = _Peer(rclpy_context)
    try:
        ready = peer.wait(lambda: peer.pub.get_subscription_count() > 0 and peer.sub.get_publisher_count() > 0
                          and peer.clock_pub.get_subscription_count() > 0, proc)
        assert ready, group.log_text('detector')
        rng = np.random.default_rng(11)
        values = rng.normal(0.0, 1.0, (40, len(NAMES))).cumsum(axis=0) * 0.2
        stamps = 5.0 + DT_S * np.arange(40)
        stamps[25:] += 0.3  # a gap longer than max_gap_s: the node resets its state there
        accepted = []
        for k, (t, v) in enumerate(zip(stamps, values)):
            peer.clock(t)
            if k == 10:  # NaN and wrong names mid-stream: rejected, no Detection, node keeps running
                bad = v.copy()
                bad[2] = math.nan
                peer.publish(t - DT_S / 2, bad)
                peer.publish(t - DT_S / 2, v, names=NAMES[::-1])
            if k == 15:  # stamps against the node clock (future, old, zero, behind the last step) and a 1e300
                huge = v.copy()
                huge[0] = 1e300
                for bad_t, bad_v in ((t + 1000.0, v), (t - 5.0, v), (0.0, v), (stamps[k - 3], v), (t - DT_S / 2, huge)):
                    peer.publish(bad_t, bad_v)
                    peer.wait(lambda: False, proc, wait_s=0.05)  # paced: the node's queue is 5 deep
            # Lock-step: the next step only once this one's Detection is back (no best-effort loss).
            assert peer.exchange(proc, t, v), f'step {k}: ' + group.log_text('detector')
            accepted.append((t, v))
    finally:
        peer.close()
        rc = group.stop('detector')
    text = group.log_text('detector')
    assert rc == 0, text
    ref = StreamingDetector(load_artifact(artifact_path), confirmation_steps=3, max_gap_s=0.05,
                            release_rule='auto')  # the node's default release rule
    expected = [ref.step(t, NAMES, v) for t, v in accepted]
    got = peer.received
    assert len(got) == len(expected) == 40
    for m, r in zip(got, expected):
        assert abs(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 - r.stamp_s) < 1e-6
        np.testing.assert_allclose(np.array(m.probabilities), r.probabilities, atol=1e-6)
        assert m.interaction == int(r.interaction) and m.interaction_name == r.interaction_name
        assert m.consecutive_steps == r.consecutive_steps and m.confirmed == r.confirmed
        assert list(m.class_names) == list(r.class_names)
        assert m.model_id == 'node-test-model' and m.confirmation_steps == 3
        assert m.header.frame_id == 'base_link'
    assert 'gap of 0.30' in text                      # the reset is logged with its reason
    assert ("input rejections: {'features.future_stamp': 1, 'features.stale_stamp': 2, "
            "'features.stamp_backwards': 1}") in text, text
    assert "'out_of_range': 1" in text and "'non_finite': 1" in text and "'non_finite_state'" not in text
    assert text.count('CONFIRMED') == sum(r.newly_confirmed for r in expected)


def test_node_refuses_a_mismatching_stream(rclpy_context, group):
    mismatch = group.procs[MISMATCH_NS]
    peer = _Peer(rclpy_context, namespace=MISMATCH_NS)
    try:
        assert peer.wait(lambda: peer.pub.get_subscription_count() > 0, mismatch), group.log_text(MISMATCH_NS)
        # The first message carries the six-feature set of another model: the node must exit, not guess.
        deadline = time.monotonic() + WAIT_S
        while mismatch.poll() is None and time.monotonic() < deadline:
            peer.publish(1.0, np.zeros(6), names=FEATURE_SETS['six'], feature_set='six')
            peer.executor.spin_once(timeout_sec=0.05)
    finally:
        peer.close()
        rc = group.stop(MISMATCH_NS)
    text = group.log_text(MISMATCH_NS)
    assert rc == 2, text
    assert 'refusing to run' in text and "missing ['z_error_m']" in text
    assert peer.received == []


@pytest.mark.parametrize('kind, expected', [('missing.pt', 'model artifact not found'),
                                             ('missing.npz', 'model artifact not found'),
                                             ('corrupt.npz', 'not a readable model artifact'),
                                             ('alone.pt', 'no numpy weights beside it')])
def test_main_exits_non_zero_on_a_bad_artifact(tmp_path, kind, expected, capfd):
    from hdi_detector.nodes.detector_node import EXIT_BAD_ARTIFACT, main

    path = tmp_path / kind
    if not kind.startswith('missing'):
        path.write_bytes(b'not a model')  # a .pt without its .npz: the numpy step does not read it
    assert main(['detector_node', '--ros-args', '-p', f'model_path:={path}']) == EXIT_BAD_ARTIFACT
    err = capfd.readouterr().err
    assert 'cannot start' in err
    assert expected in err and kind in err


def test_parameters_default_n_and_runtime_changes(rclpy_context, tmp_path):
    from rclpy.parameter import Parameter

    from hdi_detector.nodes.detector_node import DetectorNode

    # An artifact that records no n (1): the default is 0.1 s of steps at its rate, 10 at 100 Hz.
    path = random_artifact(tmp_path / 'r100.pt', np.random.default_rng(5), units=8, dense_units=4,
                           feature_rate_hz=100.0, confirmation_steps=1)
    node = DetectorNode(context=rclpy_context, parameter_overrides=[Parameter('model_path', value=str(path))])
    try:
        assert node.detector.confirmation_steps == 10 and node.detector.max_gap_s == 0.1
        assert node.detector.feature_rate_hz == 100.0 and node.detector.backend == 'numpy'
        ok = node.set_parameters([Parameter('confirmation_steps', value=7), Parameter('max_gap_s', value=0.5)])
        assert all(r.successful for r in ok)
        assert node.detector.confirmation_steps == 7 and node.detector.max_gap_s == 0.5
        bad = node.set_parameters([Parameter('max_gap_s', value=0.001)])  # below one 10 ms step
        assert not bad[0].successful and 'one feature step' in bad[0].reason
        assert node.detector.max_gap_s == 0.5
        assert not node.set_parameters([Parameter('model_path', value='other.pt')])[0].successful  # read-only
    finally:
        node.destroy_node()
    # An artifact that records its n: used as the default.
    node = DetectorNode(context=rclpy_context, parameter_overrides=[Parameter('model_path', value=str(
        random_artifact(tmp_path / 'r250.pt', np.random.default_rng(6), units=8, dense_units=4,
                        confirmation_steps=40)))])
    try:
        assert node.detector.confirmation_steps == 40
    finally:
        node.destroy_node()
