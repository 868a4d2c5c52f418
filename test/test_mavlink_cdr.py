"""The bridge's CDR templates (rosio.cdr.CdrTemplate): numbers written into pre-serialised CDR deserialise to
exactly the intended messages."""
from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from hdi_detector.rosio.cdr import CdrLayoutError, CdrTemplate, fielddefs_from_rclpy, rclpy_msgtype
from hdi_detector_msgs.msg import MotorCommands

IMU_FIELDS = ('angular_velocity', 'linear_acceleration')
POSE_FIELDS = ('pose.position', 'pose.orientation')
MOTOR_FIELDS = ('commands',)


def StampedCdrTemplate(template: bytes, msg_type: type, fields: tuple[str, ...]) -> CdrTemplate:
    """The template as mavlink_bridge_node builds it."""
    return CdrTemplate(fielddefs_from_rclpy(msg_type), rclpy_msgtype(msg_type), template, fields)


@pytest.mark.parametrize('frame_id', ['', 'b', 'base_link', 'base_link_with_a_longer_name'])
def test_imu_template_for_any_frame_id_length(frame_id: str) -> None:
    msg = Imu()
    msg.header.frame_id = frame_id
    msg.orientation_covariance[0] = -1.0
    msg.linear_acceleration_covariance[4] = 0.01
    template = StampedCdrTemplate(serialize_message(msg), Imu, IMU_FIELDS)
    for k in range(3):
        out = deserialize_message(template.fill(1_797_000_000_123_456_789 + k, (0.1 * k, -0.2, 0.3),
                                                (1.0, -2.0, 9.81 + k)), Imu)
        assert (out.header.stamp.sec, out.header.stamp.nanosec) == (1_797_000_000, 123_456_789 + k)
        assert out.header.frame_id == frame_id
        assert (out.angular_velocity.x, out.angular_velocity.y, out.angular_velocity.z) == (0.1 * k, -0.2, 0.3)
        assert (out.linear_acceleration.x, out.linear_acceleration.z) == (1.0, 9.81 + k)
        assert out.orientation_covariance[0] == -1.0 and out.linear_acceleration_covariance[4] == 0.01
        assert out.orientation.w == 1.0


def test_pose_and_motor_templates() -> None:
    pose = PoseStamped()
    pose.header.frame_id = 'world'
    t = StampedCdrTemplate(serialize_message(pose), PoseStamped, POSE_FIELDS)
    out = deserialize_message(t.fill(5, (1.0, 2.0, 3.0), (0.1, 0.2, 0.3, 0.9)), PoseStamped)
    assert (out.pose.position.x, out.pose.position.y, out.pose.position.z) == (1.0, 2.0, 3.0)
    assert (out.pose.orientation.x, out.pose.orientation.w) == (0.1, 0.9) and out.header.stamp.nanosec == 5
    motors = MotorCommands()
    motors.header.frame_id = 'base_link'
    t = StampedCdrTemplate(serialize_message(motors), MotorCommands, MOTOR_FIELDS)
    out = deserialize_message(t.fill(2_000_000_007, (0.125, 0.25, 0.5, 1.0)), MotorCommands)
    np.testing.assert_array_equal(out.commands, [0.125, 0.25, 0.5, 1.0])
    assert (out.header.stamp.sec, out.header.stamp.nanosec) == (2, 7)


def test_template_validation() -> None:
    with pytest.raises(CdrLayoutError):
        StampedCdrTemplate(b'\x01\x00' + bytes(40), Imu, IMU_FIELDS)  # big endian: not handled
    with pytest.raises(CdrLayoutError):
        StampedCdrTemplate(serialize_message(MotorCommands()), Imu, IMU_FIELDS)  # another type: past the end
    with pytest.raises(CdrLayoutError):
        StampedCdrTemplate(serialize_message(MotorCommands()), MotorCommands, IMU_FIELDS)  # no such field
    with pytest.raises(CdrLayoutError):
        StampedCdrTemplate(serialize_message(Imu()), Imu, ('header',))  # frame_id, a string: in the sample
