rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 22035142895
  starting_time:
    nanoseconds_since_epoch: 1797192255611819045
  message_count: 136
  topics_with_message_count:
    - topic_metadata:
        name: /pair1/mtd/action
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n"
        type_description_hash: ""
      message_count: 42
    - topic_metadata:
        name: /pair1/mtd/episode
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n"
        type_description_hash: ""
      message_count: 6
    - topic_metadata:
        name: /pair1/mtd/observation
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n"
        type_description_hash: ""
      message_count: 45
    - topic_metadata:
        name: /pair1/mtd/policy
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n"
        type_description_hash: ""
      message_count: 1
    - topic_metadata:
        name: /pair1/mtd/teacher
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n"
        type_description_hash: ""
      message_count: 42
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - pair1_0.mcap
  files:
    - path: pair1_0.mcap
      starting_time:
        nanoseconds_since_epoch: 1797192255611819045
      duration:
        nanoseconds: 22035142895
      message_count: 136
  custom_data: ~
  ros_distro: jazzy
