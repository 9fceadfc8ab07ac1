# The simulated robot (vidpred simulate, the sim_robot node): gripper poses as PoseStamped, the
# commanded pose as the action, push events from the recorder. Its topic names are the package
# defaults (vidpred_ros.topics.Topics; a test keeps the two equal).
camera: {topic: /camera/image_raw, type: sensor_msgs/msg/Image}
state: {source: pose, topic: /gripper/pose}
action: {source: pose, topic: /gripper/commanded_pose}
events: /push/event
