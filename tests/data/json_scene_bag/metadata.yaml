rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 3678528437
  starting_time:
    nanoseconds_since_epoch: 1798146429922045575
  message_count: 59
  topics_with_message_count:
    - topic_metadata:
        name: /mtd/action
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n"
        type_description_hash: ""
      message_count: 18
    - topic_metadata:
        name: /mtd/episode
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n"
        type_description_hash: ""
      message_count: 2
    - topic_metadata:
        name: /mtd/observation
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n"
        type_description_hash: ""
      message_count: 19
    - topic_metadata:
        name: /mtd/policy
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n"
        type_description_hash: ""
      message_count: 1
    - topic_metadata:
        name: /mtd/scene
        type: foxglove.SceneUpdate
        serialization_format: json
        offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n"
        type_description_hash: ""
      message_count: 19
    - topic_metadata:
        name: /mtd/swap
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n"
        type_description_hash: ""
      message_count: 0
    - topic_metadata:
        name: /mtd/teacher
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: "- history: keep_last\n  depth: 1000\n  reliability: reliable\n  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n"
        type_description_hash: ""
      message_count: 0
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - drive_scene_0.mcap
  files:
    - path: drive_scene_0.mcap
      starting_time:
        nanoseconds_since_epoch: 1798146429922045575
      duration:
        nanoseconds: 3678528437
      message_count: 59
  custom_data: ~
  ros_distro: jazzy
