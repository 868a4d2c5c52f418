rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 11999000000
  files:
  - duration:
      nanoseconds: 11999000000
    message_count: 36000
    path: pull.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 36000
  relative_file_paths:
  - pull.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 12000
    topic_metadata:
      name: /imu/data_raw
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 3000
    topic_metadata:
      name: /mocap/pose
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PoseStamped
      type_description_hash: 
        RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
  - message_count: 12000
    topic_metadata:
      name: /motor_commands
      offered_qos_profiles: []
      serialization_format: cdr
      type: hdi_detector_msgs/msg/MotorCommands
      type_description_hash: 
        RIHS01_5f907799d638f2f0b1ee80c9c8ab1fb68bed423ba467fc480140acb64059c0ab
  - message_count: 3000
    topic_metadata:
      name: /setpoint
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PoseStamped
      type_description_hash: 
        RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
  - message_count: 3000
    topic_metadata:
      name: /ground_truth/odom
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 3000
    topic_metadata:
      name: /ground_truth/interaction
      offered_qos_profiles: []
      serialization_format: cdr
      type: hdi_detector_msgs/msg/InteractionLabel
      type_description_hash: 
        RIHS01_520a2867b8d79802d8aceba4cc53a4cf9136b67201d6771d1a87d3c32b63f42e
  version: 9
