"""The simulated robot as a live node: predictor + planner + robot as a ROS graph without hardware.

The pushing task of ``vidpred_ros.sim.task`` (the data-collection scene of the
simulator issue, an object to push and a goal point) runs at the model's frame
rate. Each period the node publishes what a robot driver and a tracker would,
stamped with the node's clock:

| topic (``Topics``) | type | |
|---|---|---|
| image | sensor_msgs/Image rgb8 | the camera, as in the recorded bags |
| camera_info | sensor_msgs/CameraInfo | its intrinsics |
| pose | geometry_msgs/PoseStamped | measured tool pose |
| command | geometry_msgs/PoseStamped | the target being tracked this period |
| joints, joint_command | sensor_msgs/JointState | the 7 joint angles, measured and commanded (``sim_joints``) |
| goal | vidpred_ros/PixelGoal | the object's pixel now and the goal pixel (ground truth, for the planner) |
| ~/distance_to_goal | std_msgs/Float64 | metres from the object to the goal point (ground truth) |

then tracks the latest target (``Topics.target``) for one period of physics.
``~/reset`` (std_srvs/Trigger) starts the next usable scene. Parameters:
``SimRobotOptions`` (the seed, and the camera's pose) and ``PushTaskOptions``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from vidpred_ros.msg import PixelGoal
from vidpred_ros.robot.messages import pose_to_arrays
from vidpred_ros.ros.conversions import image_message, joint_message, pose_message, set_header
from vidpred_ros.ros.parameters import declare_options
from vidpred_ros.ros.runner import run_node
from vidpred_ros.sim.camera import camera_info_fields
from vidpred_ros.sim.scene import FRAME_RATE_HZ, JOINT_NAMES
from vidpred_ros.sim.task import (
    PushTask,
    PushTaskOptions,
    SimRobotOptions,
    UnusableScene,
    first_usable_task,
)
from vidpred_ros.topics import Topics

TOPICS = Topics()


class SimRobotNode(Node):
    def __init__(self, **node_options) -> None:
        """``node_options`` go to rclpy's Node (e.g. context, parameter_overrides for tests)."""
        super().__init__("sim_robot", **node_options)
        own: SimRobotOptions = declare_options(self, SimRobotOptions)
        task_options: PushTaskOptions = declare_options(self, PushTaskOptions)
        camera = replace(task_options.camera, eye=own.camera_eye, target=own.camera_target)
        self.options = replace(task_options, camera=camera)
        self.task = self._start_task(own.seed)
        self.camera_info = CameraInfo(**{k: (list(map(float, v)) if isinstance(v, np.ndarray) else v)
                                         for k, v in camera_info_fields(self.task.options.camera).items()})

        sensors = qos_profile_sensor_data
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.image_pub = self.create_publisher(Image, TOPICS.image, sensors)
        self.info_pub = self.create_publisher(CameraInfo, TOPICS.camera_info, sensors)
        self.pose_pub = self.create_publisher(PoseStamped, TOPICS.pose, sensors)
        self.command_pub = self.create_publisher(PoseStamped, TOPICS.command, sensors)
        self.joints_pub = self.create_publisher(JointState, TOPICS.joints, sensors)
        self.joint_command_pub = self.create_publisher(JointState, TOPICS.joint_command, sensors)
        self.goal_pub = self.create_publisher(PixelGoal, TOPICS.goal, reliable)
        self.distance_pub = self.create_publisher(Float64, "~/distance_to_goal", reliable)
        self.create_subscription(PoseStamped, TOPICS.target, self.on_target, reliable)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.create_timer(1.0 / FRAME_RATE_HZ, self.tick)

    def _start_task(self, first_seed: int) -> PushTask:
        """The first usable scene from ``first_seed`` on, the tool holding where it starts."""
        task = first_usable_task(first_seed, self.options)
        self.target = task.command_position
        self.get_logger().info(f"scene seed {task.seed}: push object {task.target} "
                               f"{task.initial_distance * 100:.1f} cm to its goal")
        return task

    def on_target(self, msg: PoseStamped) -> None:
        self.target = pose_to_arrays(msg)[0]

    def on_reset(self, request, response):
        try:
            task = self._start_task(self.task.seed + 1)
        except UnusableScene as error:  # the running scene goes on
            response.success, response.message = False, str(error)
            return response
        self.task.close()
        self.task = task
        response.success, response.message = True, f"scene seed {task.seed}"
        return response

    def tick(self) -> None:
        # Stamped when the period starts, as a camera stamps its exposure: rendering takes 10-40 ms, more on a
        # busy machine, and stamping after it made the frames' spacing jitter by as much.
        stamp = self.get_clock().now().nanoseconds
        task = self.task
        frame = task.observe()
        self.image_pub.publish(image_message(frame.image, stamp, TOPICS.camera_frame))
        set_header(self.camera_info, stamp, TOPICS.camera_frame)
        self.info_pub.publish(self.camera_info)
        self.pose_pub.publish(pose_message(frame.tool_position, frame.tool_orientation, stamp, TOPICS.base_frame))
        self.command_pub.publish(pose_message(self.target, frame.command_orientation, stamp, TOPICS.base_frame))
        self.joints_pub.publish(joint_message(JOINT_NAMES, frame.joint_positions, stamp, TOPICS.base_frame))
        self.joint_command_pub.publish(joint_message(JOINT_NAMES, frame.command_joints, stamp, TOPICS.base_frame))
        designated, goal_pixel = task.pixels()
        goal = PixelGoal(designated_pixels=designated.astype(np.float32).ravel().tolist(),
                         goal_pixels=goal_pixel.astype(np.float32).ravel().tolist())
        set_header(goal, stamp, TOPICS.camera_frame)
        self.goal_pub.publish(goal)
        self.distance_pub.publish(Float64(data=task.distance_to_goal()))
        task.step(self.target)

    def destroy_node(self) -> None:
        self.task.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(SimRobotNode, "sim_robot", args=args)
