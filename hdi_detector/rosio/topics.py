"""The live graph's topics and their types (README.md, "Topics"), shared by the simulator and its bag
writer, the recorder, the bag player, the offline evaluation and the tests: the one topic table."""
from __future__ import annotations

# topic (relative name) -> ROS message type
SENSOR_TOPICS: dict[str, str] = {
    'imu/data_raw': 'sensor_msgs/msg/Imu',
    'mocap/pose': 'geometry_msgs/msg/PoseStamped',
    'motor_commands': 'hdi_detector_msgs/msg/MotorCommands',
    'setpoint': 'geometry_msgs/msg/PoseStamped',
}
GROUND_TRUTH_TOPICS: dict[str, str] = {
    'ground_truth/odom': 'nav_msgs/msg/Odometry',
    'ground_truth/interaction': 'hdi_detector_msgs/msg/InteractionLabel',
}
PIPELINE_TOPICS: dict[str, str] = {
    'imu/data': 'sensor_msgs/msg/Imu',
    'odom': 'nav_msgs/msg/Odometry',
    'state/accel_world': 'geometry_msgs/msg/Vector3Stamped',
    'features': 'hdi_detector_msgs/msg/Features',
    'detection': 'hdi_detector_msgs/msg/Detection',
    'gripper/state': 'hdi_detector_msgs/msg/GripperState',
    'control/hold_position': 'std_msgs/msg/Bool',
    'control/override': 'hdi_detector_msgs/msg/ControllerOverride',
    'control/override_applied': 'hdi_detector_msgs/msg/ControllerOverride',
    'sysid/result': 'hdi_detector_msgs/msg/SystemIdentification',
}
# What the simulator publishes (sim_node) and writes into a flight's bag (sim.bag), in this order.
SIMULATOR_TOPICS: dict[str, str] = {**SENSOR_TOPICS, **GROUND_TRUTH_TOPICS}
ALL_TOPICS: dict[str, str] = {**SENSOR_TOPICS, **GROUND_TRUTH_TOPICS, **PIPELINE_TOPICS}
# Published with qos_profile_sensor_data (best effort): subscribe best effort to these (hdi_detector.nodes.qos).
BEST_EFFORT_TOPICS = frozenset({'imu/data_raw', 'motor_commands', 'mocap/pose', 'ground_truth/odom'})
# Published transient local (latched): a late subscriber asks for the last value with the same durability.
LATCHED_TOPICS = frozenset({'control/hold_position'})

# What the demo and the system tests record: everything but the estimator's 1 kHz outputs, which
# replay recomputes from imu/data_raw + mocap/pose (recording them would double the recorder's load).
FLIGHT_RECORD_TOPICS: dict[str, str] = {t: ty for t, ty in ALL_TOPICS.items()
                                        if t not in ('imu/data', 'odom', 'state/accel_world')}
