# An arm recorded in joint space: sensor_msgs/JointState at 100-1000 Hz (the state: the named
# joints, in this order), the commanded joint positions on another JointState topic (the action),
# a compressed camera, no push markers. Edit the names and topics to your robot's.
camera: {topic: /camera/color/image_raw/compressed, type: sensor_msgs/msg/CompressedImage}
state:
  source: joints
  topic: /joint_states
  joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
action: {source: joints, topic: /joint_commands}
