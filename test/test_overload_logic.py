"""Issue 20 item 5, the logic behind graceful overload (pure, no rclpy, no timing): fed far denser held inputs
than the state stream, the extractor still emits every step, with the values stamp-order feeding gives; a step
missing an input is never emitted but counted; a hole in the step sequence is counted by the detector and
restarts its confirmation count, so no confirmation spans missing steps; the feature node's raw-message reader
gives the values rclpy's deserialisation gives and refuses bytes that are not the type."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hdi_detector.features.extractor import FeatureExtractor

RATE_HZ = 100.0


def _streams(rng: np.random.Generator, seconds: float, state_hz: float, motor_hz: float, setpoint_hz: float):
    """Time-ordered (stamp_s, kind, payload) of a hovering vehicle's four inputs at the given rates."""
    out = []
    for k in range(int(seconds * motor_hz)):
        out.append((k / motor_hz, 0, tuple(0.59 + 0.01 * rng.standard_normal(4))))
    for k in range(int(seconds * setpoint_hz)):
        out.append((k / setpoint_hz, 1, ((0.0, 0.0, 1.0), 0.0)))
    for k in range(int(seconds * state_hz)):
        q = (1.0, 0.0, 0.0, 0.0)
        out.append((k / state_hz, 2, (q, (0.0, 0.0, 1.0 + 0.01 * rng.standard_normal()),
                                       tuple(0.1 * rng.standard_normal(3)))))
    return sorted(out, key=lambda e: (e[0], e[1]))   # held inputs before the state of the same stamp


def _feed(ex: FeatureExtractor, events) -> list:
    steps = []
    for t, kind, payload in events:
        if kind == 0:
            ex.update_motors(t, payload)
        elif kind == 1:
            ex.update_setpoint(t, *payload)
        else:
            steps += ex.update_state_arrays(t, *payload)
    return steps


def test_dense_held_inputs_ahead_of_a_lagging_state_stream_lose_no_step():
    """Motor commands and setpoints at 5 kHz arriving 0.5 s ahead of the state stream (a node short of CPU drains
    the held inputs first): every step is emitted, with the same values as in stamp order. With a history of 256
    raw samples (51 ms at 5 kHz) every step was skipped as 'no_motors' (the collapse issue 20 measured at 5x)."""
    events = _streams(np.random.default_rng(3), 2.0, 1000.0, 5000.0, 5000.0)
    in_order = FeatureExtractor('six_ez', RATE_HZ)
    ref = _feed(in_order, events)
    lagging = FeatureExtractor('six_ez', RATE_HZ)
    held = [e for e in events if e[1] != 2]
    states = [e for e in events if e[1] == 2]
    steps, h = [], 0
    for t, kind, payload in states:       # the held streams run 0.5 s ahead of the states
        while h < len(held) and held[h][0] <= t + 0.5:
            steps += _feed(lagging, [held[h]])
            h += 1
        steps += _feed(lagging, [(t, kind, payload)])
    assert not lagging.rejections, dict(lagging.rejections)
    assert len(steps) == len(ref) >= 190
    for a, b in zip(steps, ref):
        assert a.stamp_s == b.stamp_s
        np.testing.assert_array_equal(a.values, b.values)
    # The held history is per feature period: bounded whatever the input rate.
    assert len(lagging._motors) <= FeatureExtractor.HISTORY


def test_a_step_missing_an_input_is_never_emitted_and_is_counted():
    """Motor commands stop for 0.3 s (lost, or the node shed them): those steps are skipped, counted as
    stale_motors, and every step emitted carries fresh inputs of its own."""
    events = [e for e in _streams(np.random.default_rng(4), 2.0, 1000.0, 1000.0, 250.0)
              if not (e[1] == 0 and 1.0 < e[0] < 1.3)]
    ex = FeatureExtractor('six_ez', RATE_HZ)
    steps = _feed(ex, events)
    stamps = np.array([s.stamp_s for s in steps])
    skipped = ex.rejections['stale_motors'] + ex.rejections['no_motors']
    assert skipped > 0
    assert len(steps) + skipped + ex.rejections['stale_state'] == round(stamps[-1] * RATE_HZ) + 1   # every boundary from 0
    # A step at b uses motors no older than max_motor_age_s: none between 1.1 s and 1.3 s.
    assert not ((stamps > 1.0 + ex.max_motor_age_ns * 1e-9 + 1e-9) & (stamps < 1.3)).any()


def _pull_artifact():
    """The shipped default with its output bias pushed to 'pull': a detector that says pull on every step."""
    from hdi_detector.artifact import load_numpy_artifact

    art = load_numpy_artifact()
    weights = dict(art.weights)
    bias = np.array(weights['head.bias'], dtype=np.float32)
    bias[list(art.class_names).index('pull')] += 1000.0
    weights['head.bias'] = bias
    return dataclasses.replace(art, weights=weights)


def test_a_hole_in_the_steps_restarts_the_confirmation_count_and_is_counted():
    from hdi_detector.detection.streaming import StreamingDetector

    art = _pull_artifact()
    n = 8
    det = StreamingDetector(art, n, max_gap_s=0.1, release_rule='none')
    names = list(det.feature_names)
    x = np.asarray(art.norm_mean, dtype=np.float64)
    period = 1.0 / det.feature_rate_hz
    counts, confirmed = [], []
    # 7 steps, a hole of one step (lost), 7 steps, a hole of three, 8 steps: only the last run confirms.
    stamps = [k * period for k in [*range(7), *range(8, 15), *range(18, 26)]]
    for t in stamps:
        r = det.step(t, names, x)
        assert r is not None and r.interaction_name == 'pull'
        counts.append(r.consecutive_steps)
        confirmed.append(r.confirmed)
    assert counts == [*range(1, 8), *range(1, 8), *range(1, 9)]
    assert confirmed == [False] * 21 + [True]
    assert det.missing_steps == 1 + 3
    assert not det.resets   # holes shorter than max_gap_s keep the LSTM state; only the count restarts


@pytest.mark.parametrize('frame_id', ['', 'odom', 'a_much_longer_world_frame'])
def test_raw_reader_matches_rclpy_deserialisation(frame_id):
    from geometry_msgs.msg import PoseStamped, Vector3Stamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    from hdi_detector.nodes.feature_node import ACCEL_FIELDS, ODOM_FIELDS, SETPOINT_FIELDS
    from hdi_detector.nodes.raw_inputs import RawReader
    from hdi_detector.rosio.stamps import header_s, set_stamp
    from hdi_detector_msgs.msg import MotorCommands

    rng = np.random.default_rng(5)
    odom, accel, sp, motors = Odometry(), Vector3Stamped(), PoseStamped(), MotorCommands()
    for m in (odom, accel, sp, motors):
        m.header.frame_id = frame_id
        set_stamp(m.header.stamp, 1700000000.123456789)
    odom.child_frame_id = 'base_link'
    p, q = odom.pose.pose.position, odom.pose.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = map(float, rng.standard_normal(7))
    odom.pose.covariance = list(map(float, rng.standard_normal(36)))
    accel.vector.x, accel.vector.y, accel.vector.z = map(float, rng.standard_normal(3))
    sp.pose.position.z, sp.pose.orientation.w = 1.5, 1.0
    motors.commands = list(map(float, rng.random(4)))
    cases = [(Odometry, odom, ODOM_FIELDS, (p.x, p.y, p.z, q.x, q.y, q.z, q.w)),
             (Vector3Stamped, accel, ACCEL_FIELDS, (accel.vector.x, accel.vector.y, accel.vector.z)),
             (PoseStamped, sp, SETPOINT_FIELDS, (0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 1.0)),
             (MotorCommands, motors, ('commands',), tuple(float(u) for u in motors.commands))]
    for cls, msg, fields, expected in cases:
        reader = RawReader(cls, fields)
        data = serialize_message(msg)
        stamp_s, values = reader.read(data)
        assert stamp_s == header_s(msg.header)
        assert values == expected, cls.__name__
        assert reader.read(data[:12]) is None                   # truncated
        assert reader.read(b'\x00\x00' + data[2:]) is None      # not little-endian plain CDR
    # Another type's bytes of a different length: no layout of this type fits, refused.
    assert RawReader(Odometry, ODOM_FIELDS).read(serialize_message(accel)) is None
