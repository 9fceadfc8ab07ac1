# The simulated KUKA iiwa in joint space (`vidpred simulate --joint-states`): the same camera and
# pushes as `sim`, with the 7 joint angles as state and the commanded ones as action.
camera: {topic: /camera/image_raw, type: sensor_msgs/msg/Image}
state:
  source: joints
  topic: /joint_states
  joints: [lbr_iiwa_joint_1, lbr_iiwa_joint_2, lbr_iiwa_joint_3, lbr_iiwa_joint_4, lbr_iiwa_joint_5,
           lbr_iiwa_joint_6, lbr_iiwa_joint_7]
action: {source: joints, topic: /joint_commands}
events: /push/event
