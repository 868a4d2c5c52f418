<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hdi_detector</name>
  <version>0.1.0</version>
  <description>Touch-based human-drone interaction detection for multirotors: Madgwick + mocap state estimation, force-signature features, streaming LSTM detection with n-step confirmation, MRFT/DNN-MRFT normalisation, gripper handover, MAVLink bridge and a pure-Python quadrotor simulator.</description>
  <maintainer email="maintainers@users.noreply.github.com">hdi_detector maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>hdi_detector_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosidl_generator_py</exec_depend>
  <!-- System keys, each checked against rosdistro's rosdep/python.yaml (test/rosdep_keys.yaml names the
       source of each; test/test_package_deps.py checks this file against it and the imports). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- pip keys (no Ubuntu 24.04 package): rosdep runs pip for them. rosbags brings its own lz4 and
       backports.zstd (its pip requirements), which hdi_detector.rosio.mcap imports for compressed chunks. -->
  <exec_depend>python3-pymavlink-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- torch is needed to train (train, evaluate, tests, the detector's optional torch step), not to run the
       onboard nodes, which never import it (doc/onboard.md): a vehicle installs with `rosdep install ... -t exec`
       and skips it. Not on rosdep at all
       (pip by hand, doc/install.md): optuna (train's hyper-parameter search), dynamixel-sdk (the real AX-12A
       gripper backend), ahrs (a test's reference Madgwick). -->
  <test_depend>python3-torch</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
