rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  relative_file_paths:
  - bag_0.mcap
  duration:
    nanoseconds: 10800000000000
  starting_time:
    nanoseconds_since_epoch: 1767254400000000000
  message_count: 5223
  topics_with_message_count:
  - topic_metadata:
      name: /axis/joint_states
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 4861
  - topic_metadata:
      name: /axis/temperature/nut
      type: sensor_msgs/msg/Temperature
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_72514a14126ab9f8a9abec974c78e5610a367b59db5da355ff1fb982d5bad4b8
    message_count: 181
  - topic_metadata:
      name: /axis/temperature/ambient_1
      type: sensor_msgs/msg/Temperature
      serialization_format: cdr
      offered_qos_profiles: []
      type_description_hash: RIHS01_72514a14126ab9f8a9abec974c78e5610a367b59db5da355ff1fb982d5bad4b8
    message_count: 181
  compression_format: ''
  compression_mode: ''
  files:
  - path: bag_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1767254400000000000
    duration:
      nanoseconds: 10800000000000
    message_count: 5223
  custom_data: null
  ros_distro: rosbags
