"""The planner node: visual MPC through the predictor's service.

It follows a goal (vidpred_ros/PixelGoal: designated and goal pixels in the
camera image), plans with CEM (``vidpred_ros.plan.mpc``), every candidate scored
by the predictor node's service (the designated-pixel cost, computed on the
server), publishes the first ``execute_steps`` actions of the best plan as the
tool's target (geometry_msgs/PoseStamped) one per control period, and replans.
Until a goal and a gripper pose arrive it waits. Names: ``vidpred_ros.topics.Topics``.

The planning loop runs in the main thread and waits for each service answer
while the executor spins the subscriptions and the client's responses in
another (a blocking call inside a callback could deadlock); a stop request
ends a wait at once.
"""

from __future__ import annotations

import array
import threading
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from vidpred_ros.data.vectors import pose_message_to_vector
from vidpred_ros.errors import InputError
from vidpred_ros.messages import pose_to_arrays
from vidpred_ros.msg import PixelGoal
from vidpred_ros.plan.mpc import ControlOptions, PlanarMoves, PlannerOptions, VisualMPC
from vidpred_ros.ros.conversions import pose_message
from vidpred_ros.ros.parameters import declare_options
from vidpred_ros.ros.runner import run_node
from vidpred_ros.srv import PredictActions
from vidpred_ros.topics import Topics

TOPICS = Topics()


class PlannerNode(Node):
    def __init__(self, **node_options) -> None:
        """``node_options`` go to rclpy's Node (e.g. context, parameter_overrides for tests)."""
        super().__init__("planner", **node_options)
        planner: PlannerOptions = declare_options(self, PlannerOptions)
        own: ControlOptions = declare_options(self, ControlOptions)
        moves = PlanarMoves(own.workspace_low, own.workspace_high, planner.max_step)
        self.mpc = VisualMPC(moves, planner, own.seed)
        self.execute_steps = planner.execute_steps
        self.period = 1.0 / own.rate_hz
        self.timeout = own.service_timeout

        self.lock = threading.Lock()
        self.pose: PoseStamped | None = None
        self.goal: PixelGoal | None = None
        self.commanded: np.ndarray | None = None  # the last target sent, where the next plan starts
        group = ReentrantCallbackGroup()
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(PoseStamped, TOPICS.pose, self.on_pose, qos_profile_sensor_data,
                                 callback_group=group)
        self.create_subscription(PixelGoal, TOPICS.goal, self.on_goal, reliable, callback_group=group)
        self.target_pub = self.create_publisher(PoseStamped, TOPICS.target, reliable)
        self.client = self.create_client(PredictActions, TOPICS.predict, callback_group=group)
        self.get_logger().info(f"CEM {planner.samples} x {planner.iterations} over {self.mpc.horizon} steps, "
                               f"executing {self.execute_steps} per plan")

    def on_pose(self, msg: PoseStamped) -> None:
        with self.lock:
            self.pose = msg

    def on_goal(self, msg: PixelGoal) -> None:
        with self.lock:
            self.goal = msg

    # -- planning ----------------------------------------------------------------------------
    def score(self, actions: np.ndarray, goal: PixelGoal, stop: threading.Event) -> np.ndarray:
        """Costs of (N, T, 5) candidates from the predictor's service; InputError says why not."""
        request = PredictActions.Request()
        request.actions = array.array("f", actions.astype(np.float32).tobytes())
        request.num_candidates, request.horizon = int(actions.shape[0]), int(actions.shape[1])
        request.designated_pixels, request.goal_pixels = goal.designated_pixels, goal.goal_pixels
        answered = threading.Event()
        future = self.client.call_async(request)
        future.add_done_callback(lambda _: answered.set())
        deadline = time.monotonic() + self.timeout
        while not answered.wait(0.05):
            if stop.is_set() or time.monotonic() > deadline:
                self.client.remove_pending_request(future)
                raise InputError("stopped" if stop.is_set()
                                 else f"the predictor did not answer within {self.timeout:g} s")
        response = future.result()
        if not response.success:
            raise InputError(f"the predictor refused: {response.message}")
        return np.asarray(response.costs, dtype=np.float64)

    def plan_once(self, stop: threading.Event) -> list[np.ndarray]:
        """One CEM plan from the latest pose and goal: the actions to execute now."""
        with self.lock:
            pose, goal = self.pose, self.goal
        start = self.commanded if self.commanded is not None else pose_message_to_vector(pose)
        step = self.mpc.plan(start, lambda actions: self.score(actions, goal, stop))
        self.mpc.executed(self.execute_steps)
        self.get_logger().info(f"planned in {step.seconds:.2f} s, cost {step.cost:.3f}")
        return list(step.actions[:self.execute_steps])

    def run(self, stop: threading.Event) -> None:
        """Plan, execute one action per control period, replan; until ``stop`` is set."""
        queue: list[np.ndarray] = []
        while not stop.is_set() and rclpy.ok(context=self.context):
            tick = time.monotonic()
            with self.lock:
                ready = self.pose is not None and self.goal is not None
            if not ready:
                self.get_logger().info("waiting for a gripper pose and a goal", throttle_duration_sec=5.0)
            elif not queue:
                if not self.client.wait_for_service(timeout_sec=1.0):
                    self.get_logger().info("waiting for the predictor service", throttle_duration_sec=5.0)
                else:
                    try:
                        queue = self.plan_once(stop)
                        continue  # planning took its time: send the first action at once
                    except InputError as error:
                        self.get_logger().warning(f"no plan: {error}", throttle_duration_sec=5.0)
            else:
                self.publish_target(queue.pop(0))
            stop.wait(max(0.0, self.period - (time.monotonic() - tick)))

    def publish_target(self, action: np.ndarray) -> None:
        with self.lock:
            orientation = pose_to_arrays(self.pose)[1]  # the planner moves x, y; the tool keeps its attitude
            frame_id = self.pose.header.frame_id
        self.commanded = np.asarray(action, dtype=np.float32)
        self.target_pub.publish(pose_message(action[:3], orientation, self.get_clock().now().nanoseconds, frame_id))


def main(args: list[str] | None = None) -> int:
    return run_node(PlannerNode, "planner", num_threads=2, work=PlannerNode.run, args=args)
