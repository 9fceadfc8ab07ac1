"""Topic, frame and service names of the simulated robot and the planning graph: the one owner.

The simulator records these, the sim robot mapping names them (a test keeps the
two equal), and the planner and sim_robot nodes use them. This module imports
nothing heavy, so launch files can use it.
"""

from __future__ import annotations

from dataclasses import dataclass

from vidpred_ros.options import option


@dataclass(frozen=True)
class Topics:
    """Topic and frame names a pushing robot publishes: the one owner of their defaults
    (simulator, converter, nodes and launch files read them here)."""

    image: str = option("/camera/image_raw", "camera (sensor_msgs/Image)")
    camera_info: str = option("/camera/camera_info", "camera intrinsics (sensor_msgs/CameraInfo)")
    pose: str = option("/gripper/pose", "measured gripper pose (geometry_msgs/PoseStamped)")
    command: str = option("/gripper/commanded_pose", "commanded gripper pose (geometry_msgs/PoseStamped)")
    events: str = option("/push/event", "push boundaries (std_msgs/String, JSON)")
    joints: str = option("/joint_states", "measured joint angles (sensor_msgs/JointState; simulate --joint-states)")
    joint_command: str = option("/joint_commands", "commanded joint angles (sensor_msgs/JointState)")
    target: str = option("/gripper/target_pose", "where the planner sends the tool (geometry_msgs/PoseStamped)")
    goal: str = option("/planner/goal", "the planner's goal (vidpred_ros/PixelGoal)")
    predict: str = option("/predictor/predict", "the predictor's service (vidpred_ros/PredictActions)")
    diagnostics: str = option("/diagnostics", "the nodes' health (diagnostic_msgs/DiagnosticArray)")
    camera_frame: str = option("camera_optical_frame", "frame of the camera images")
    base_frame: str = option("base_link", "frame of the gripper poses")
