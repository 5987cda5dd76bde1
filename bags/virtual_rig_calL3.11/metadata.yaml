rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 14458089347
  files:
  - duration:
      nanoseconds: 14458089347
    message_count: 14719
    path: virtual_rig_calL3.11_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797165563852822932
  message_count: 14719
  relative_file_paths:
  - virtual_rig_calL3.11_0.mcap
  ros_distro: jazzy
  starting_time:
    nanoseconds_since_epoch: 1797165563852822932
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 1447
    topic_metadata:
      name: /robochlam/actuator/actuation
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 0
        durability: volatile
        history: system_default
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: robochlam_msgs/msg/Actuation
      type_description_hash: 
        RIHS01_7ee14882d408470712503295253ec69abdb5267aa0e588cc818123b9fe51ac6b
  - message_count: 1442
    topic_metadata:
      name: /robochlam/actuator/joint_states
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 0
        durability: volatile
        history: system_default
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 346
    topic_metadata:
      name: /robochlam/tail/shape/measured
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 0
        durability: volatile
        history: system_default
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: robochlam_msgs/msg/TailShape
      type_description_hash: 
        RIHS01_8231616f8616c8fd5e9247352bd5d9f44d6ff2867cd6cba797b173658cefc256
  - message_count: 11484
    topic_metadata:
      name: /robochlam/thrust/measured
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 0
        durability: volatile
        history: system_default
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: 
        RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  version: 9
