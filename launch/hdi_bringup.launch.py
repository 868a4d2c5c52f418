"""Onboard bring-up for a real Jazzy install (the same nodes as ``ros2 run hdi_detector bringup``).

    ros2 launch hdi_detector hdi_bringup.launch.py platform:=qdrone
    ros2 launch hdi_detector hdi_bringup.launch.py platform:=qdrone_payload sim:=true use_sim_time:=true
    ros2 launch hdi_detector hdi_bringup.launch.py platform:=qdrone fifo_priority:=50   # real-time chain

fifo_priority > 0 runs the detection chain (estimator, feature and detector nodes) under SCHED_FIFO with
``chrt -f`` as the launch prefix (root or CAP_SYS_NICE / an rtprio limit in /etc/security/limits.conf):
its end-to-end p99 then stays within a few milliseconds on a loaded computer (README, detector section).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

ONBOARD_NODES = ('estimator_node', 'feature_node', 'detector_node', 'gripper_node')
DETECTION_CHAIN = ('estimator_node', 'feature_node', 'detector_node')
# sim_node holds sim time until the onboard nodes subscribe (bringup.SENSOR_SUBSCRIBERS).
SIM_WAITS_FOR = ('imu/data_raw', 'mocap/pose', 'motor_commands', 'setpoint')


def generate_launch_description() -> LaunchDescription:
    platform = LaunchConfiguration('platform')
    use_sim_time = LaunchConfiguration('use_sim_time')
    params = PathJoinSubstitution([FindPackageShare('hdi_detector'), 'config',
                                   PythonExpression(["'", platform, ".yaml'"])])
    priority = LaunchConfiguration('fifo_priority')
    chrt = PythonExpression(["'chrt -f ' + str(", priority, ") if int(", priority, ") > 0 else ''"])
    nodes = [Node(package='hdi_detector', executable=name, name=name, output='screen',
                  parameters=[params, {'use_sim_time': use_sim_time}],
                  prefix=chrt if name in DETECTION_CHAIN else None) for name in ONBOARD_NODES]
    sysid = Node(package='hdi_detector', executable='sysid_node', name='sysid_node', output='screen',
                 parameters=[params, {'use_sim_time': use_sim_time}], condition=IfCondition(LaunchConfiguration('sysid')))
    sim = Node(package='hdi_detector', executable='sim_node', name='sim_node', output='screen',
               parameters=[params, {'platform': platform, 'scenario': LaunchConfiguration('scenario'),
                                    'wait_for_subscribers': list(SIM_WAITS_FOR)}],
               condition=IfCondition(LaunchConfiguration('sim')))
    return LaunchDescription([
        DeclareLaunchArgument('platform', default_value='qdrone', description='config/<platform>.yaml'),
        DeclareLaunchArgument('use_sim_time', default_value='false'),
        DeclareLaunchArgument('sim', default_value='false', description='also start sim_node'),
        DeclareLaunchArgument('scenario', default_value='hover', description='sim_node scenario'),
        DeclareLaunchArgument('sysid', default_value='false', description='also start sysid_node'),
        DeclareLaunchArgument('fifo_priority', default_value='0',
                              description='> 0: SCHED_FIFO priority (chrt -f) of the estimator, feature and detector nodes'),
        *nodes, sysid, sim,
    ])
