"""Onboard bring-up for a real Jazzy install (the same nodes as ``ros2 run hdi_detector bringup``).

    ros2 launch hdi_detector hdi_bringup.launch.py platform:=qdrone
    ros2 launch hdi_detector hdi_bringup.launch.py platform:=qdrone_payload sim:=true use_sim_time:=true
    ros2 launch hdi_detector hdi_bringup.launch.py platform:=qdrone fifo_priority:=50   # real-time chain
    ros2 launch hdi_detector hdi_bringup.launch.py platform:=qdrone namespace:=uav1 bridge:=true \\
        discovery_range:=SUBNET log_level:=debug respawn:=true

fifo_priority > 0 runs the detection chain (estimator, feature and detector nodes) under SCHED_FIFO with
``chrt -f`` as the launch prefix (root or CAP_SYS_NICE / an rtprio limit in /etc/security/limits.conf):
its end-to-end p99 then stays within a few milliseconds on a loaded computer (README, detector section).
discovery_range sets ROS_AUTOMATIC_DISCOVERY_RANGE for every node (LOCALHOST by default: nothing leaves the
companion computer; SUBNET lets a ground station see the topics, and publish to them: doc/security.md).
namespace puts the graph under a ROS namespace; the gripper then trusts that namespace's detector and estimator
(and sysid_node sets G on that namespace's feature node), as ``bringup --namespace`` does.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, GroupAction, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node, PushRosNamespace
from launch_ros.substitutions import FindPackageShare

ONBOARD_NODES = ('estimator_node', 'feature_node', 'detector_node', 'gripper_node')
DETECTION_CHAIN = ('estimator_node', 'feature_node', 'detector_node')
# sim_node holds sim time until the onboard nodes subscribe (bringup.SENSOR_SUBSCRIBERS).
SIM_WAITS_FOR = ('imu/data_raw', 'mocap/pose', 'motor_commands', 'setpoint')
# Parameters naming another node of the graph by its fully qualified name (bringup.namespaced_links).
NAMESPACED_LINKS = {'gripper_node': {'detector_node': 'detector_node', 'estimator_node': 'estimator_node'},
                    'sysid_node': {'feature_node': 'feature_node', 'vehicle_node': 'sim_node'}}
DISCOVERY_RANGES = ('LOCALHOST', 'SUBNET', 'SYSTEM_DEFAULT', 'OFF')


def _fully_qualified(node: str):
    """'/<namespace>/<node>' ('/<node>' without a namespace), evaluated when the launch runs."""
    ns = LaunchConfiguration('namespace')
    return PythonExpression(["'/' + '/'.join(t for t in ('", ns, "'.strip('/'), '", node, "') if t)"])


def generate_launch_description() -> LaunchDescription:
    platform = LaunchConfiguration('platform')
    use_sim_time = LaunchConfiguration('use_sim_time')
    params = PathJoinSubstitution([FindPackageShare('hdi_detector'), 'config',
                                   PythonExpression(["'", platform, ".yaml'"])])
    priority = LaunchConfiguration('fifo_priority')
    chrt = PythonExpression(["'chrt -f ' + str(", priority, ") if int(", priority, ") > 0 else ''"])
    common = {'output': 'screen', 'respawn': LaunchConfiguration('respawn'), 'respawn_delay': 1.0,
              'ros_arguments': ['--log-level', LaunchConfiguration('log_level')]}

    def links(name: str) -> list:
        return [{k: _fully_qualified(v) for k, v in NAMESPACED_LINKS.get(name, {}).items()}]

    nodes = [Node(package='hdi_detector', executable=name, name=name,
                  parameters=[params, {'use_sim_time': use_sim_time}, *links(name)],
                  prefix=chrt if name in DETECTION_CHAIN else None, **common) for name in ONBOARD_NODES]
    sysid = Node(package='hdi_detector', executable='sysid_node', name='sysid_node',
                 parameters=[params, {'use_sim_time': use_sim_time}, *links('sysid_node')],
                 condition=IfCondition(LaunchConfiguration('sysid')), **common)
    bridge = Node(package='hdi_detector', executable='mavlink_bridge_node', name='mavlink_bridge_node',
                  parameters=[params, {'use_sim_time': use_sim_time}],
                  condition=IfCondition(LaunchConfiguration('bridge')), **common)
    sim = Node(package='hdi_detector', executable='sim_node', name='sim_node',
               parameters=[params, {'platform': platform, 'scenario': LaunchConfiguration('scenario'),
                                    'wait_for_subscribers': list(SIM_WAITS_FOR)}],
               condition=IfCondition(LaunchConfiguration('sim')), **common)
    return LaunchDescription([
        DeclareLaunchArgument('platform', default_value='qdrone', description='config/<platform>.yaml'),
        DeclareLaunchArgument('use_sim_time', default_value='false'),
        DeclareLaunchArgument('sim', default_value='false', description='also start sim_node'),
        DeclareLaunchArgument('scenario', default_value='hover', description='sim_node scenario'),
        DeclareLaunchArgument('sysid', default_value='false', description='also start sysid_node'),
        DeclareLaunchArgument('bridge', default_value='false',
                              description='also start mavlink_bridge_node (PX4/ArduPilot over MAVLink)'),
        DeclareLaunchArgument('fifo_priority', default_value='0',
                              description='> 0: SCHED_FIFO priority (chrt -f) of the estimator, feature and detector nodes'),
        DeclareLaunchArgument('namespace', default_value='', description='ROS namespace of every node'),
        DeclareLaunchArgument('log_level', default_value='info', description='every node\'s log level'),
        DeclareLaunchArgument('respawn', default_value='false',
                              description='restart a node that exits (a respawned gripper closes as at power-up)'),
        DeclareLaunchArgument('discovery_range', default_value='LOCALHOST', choices=list(DISCOVERY_RANGES),
                              description='ROS_AUTOMATIC_DISCOVERY_RANGE of every node'),
        SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE', LaunchConfiguration('discovery_range')),
        GroupAction([PushRosNamespace(LaunchConfiguration('namespace')), *nodes, sysid, bridge, sim]),
    ])
