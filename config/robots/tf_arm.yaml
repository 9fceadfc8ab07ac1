# An arm whose driver publishes its kinematic chain on /tf (joint positions through
# robot_state_publisher) and its fixed links on /tf_static, with a compressed colour camera and no
# push markers: the state is the tool frame in the base frame, composed along the chain and
# interpolated at the training rate; the action is the next measured state. Edit the frames and
# topic to your robot's (`vidpred inspect BAG` lists them).
camera: {topic: /camera/color/image_raw/compressed, type: sensor_msgs/msg/CompressedImage}
state: {source: tf, parent: base_link, child: tool0}
action: {source: next_state}
