rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 4592999872
  files:
  - duration:
      nanoseconds: 4592999872
    message_count: 3759
    path: excerpt_ros2.db3
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
  message_count: 3759
  relative_file_paths:
  - excerpt_ros2.db3
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  storage_identifier: sqlite3
  topics_with_message_count:
  - message_count: 460
    topic_metadata:
      name: /ins/imu
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 23
    topic_metadata:
      name: /ins/nav_sat_fix
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/NavSatFix
      type_description_hash: 
        RIHS01_62223ab3fe210a15976021da7afddc9e200dc9ec75231c1b6a557fc598a65404
  - message_count: 46
    topic_metadata:
      name: /ins/velocity
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/TwistStamped
      type_description_hash: 
        RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64
  - message_count: 46
    topic_metadata:
      name: /ins/odometry
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 460
    topic_metadata:
      name: /ins/ncom
      offered_qos_profiles: []
      serialization_format: cdr
      type: oxts_msgs/msg/Ncom
      type_description_hash: 
        RIHS01_f09b10430496831401822b40aa3471bf9e74d4419ad821a734bd54538645c99d
  - message_count: 2540
    topic_metadata:
      name: /can/rx
      offered_qos_profiles: []
      serialization_format: cdr
      type: can_msgs/msg/Frame
      type_description_hash: 
        RIHS01_0cdc7d15657573ee6ff151e5cc1943888301e370d957e2c077a154f4755fd976
  - message_count: 92
    topic_metadata:
      name: /lapkit/controller
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 92
    topic_metadata:
      name: /lapkit/truth
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  version: 9
