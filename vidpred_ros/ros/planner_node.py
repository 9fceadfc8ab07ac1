"""The planner node: visual MPC through the predictor's service.

It follows a goal (vidpred_ros/PixelGoal: designated and goal pixels in the
camera image), plans with CEM (``vidpred_ros.plan.mpc``), every candidate scored
by the predictor node's service (the designated-pixel cost, computed on the
server), publishes the first ``execute_steps`` actions of the best plan as the
tool's target (geometry_msgs/PoseStamped) one per control period, and replans.
Until a goal and a gripper pose arrive it waits. Names: ``vidpred_ros.topics.Topics``.

Each plan has a time budget (``plan_seconds``): before every CEM iteration the
node asks the predictor what its candidates cost now (``estimate_only``) and
sizes the iteration to the time left (``plan.budget``), splitting it into
calls that each fit the predictor's own ``max_request_seconds``; when the time
is spent, or a call is refused for time, the best plan so far is executed.
``/diagnostics`` says how many plans were made and how the last one was sized.

The planning loop runs in the main thread and waits for each service answer
while a single-threaded executor spins the subscriptions and the client's
responses in another (a blocking call inside a callback could deadlock); a
stop request ends a wait at once.
"""

from __future__ import annotations

import array
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from vidpred_ros.errors import InputError
from vidpred_ros.msg import PixelGoal
from vidpred_ros.plan.budget import PlanBudget
from vidpred_ros.plan.cem import Interrupted
from vidpred_ros.plan.mpc import ControlOptions, PlanarMoves, PlannerOptions, VisualMPC
from vidpred_ros.robot.messages import ns_to_stamp_fields, pose_to_arrays
from vidpred_ros.robot.vectors import pose_message_to_vector
from vidpred_ros.ros.conversions import pose_message
from vidpred_ros.ros.parameters import declare_options
from vidpred_ros.ros.runner import run_node
from vidpred_ros.srv import PredictActions
from vidpred_ros.topics import Topics

TOPICS = Topics()
#: The share of the predictor's per-request budget a call is sized to (its estimate is a forecast).
CALL_SHARE = 0.8
#: Seconds before planning again after a plan failed.
RETRY_S = 1.0


class Stopped(InputError):
    """The node is stopping: no plan (not the best so far), and nothing to warn about."""


class PlannerNode(Node):
    def __init__(self, **node_options) -> None:
        """``node_options`` go to rclpy's Node (e.g. context, parameter_overrides for tests)."""
        super().__init__("planner", **node_options)
        planner: PlannerOptions = declare_options(self, PlannerOptions)
        own: ControlOptions = declare_options(self, ControlOptions)
        moves = PlanarMoves(own.workspace_low, own.workspace_high, planner.max_step)
        self.planner, self.own = planner, own
        self.mpc = VisualMPC(moves, planner, own.seed)
        self.execute_steps = planner.execute_steps
        self.period = 1.0 / own.rate_hz
        self.timeout = own.service_timeout

        self.lock = threading.Lock()
        self.pose: PoseStamped | None = None
        self.goal: PixelGoal | None = None
        self.commanded: np.ndarray | None = None  # the last target sent, where the next plan starts
        self.stats = {"plans": 0, "failed": 0, "last plan s": "-", "last plan": "-", "last failure": "-"}
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(PoseStamped, TOPICS.pose, self.on_pose, qos_profile_sensor_data)
        self.create_subscription(PixelGoal, TOPICS.goal, self.on_goal, reliable)
        self.target_pub = self.create_publisher(PoseStamped, TOPICS.target, reliable)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, TOPICS.diagnostics, 10)
        self.client = self.create_client(PredictActions, TOPICS.predict)
        self.create_timer(1.0, self.on_tick)
        self.get_logger().info(f"CEM {planner.samples} x {planner.iterations} over {self.mpc.horizon} steps within "
                               f"{own.plan_seconds:g} s per plan, executing {self.execute_steps} per plan")

    def on_pose(self, msg: PoseStamped) -> None:
        with self.lock:
            self.pose = msg

    def on_goal(self, msg: PixelGoal) -> None:
        with self.lock:
            self.goal = msg

    def on_tick(self) -> None:
        with self.lock:
            stats = dict(self.stats)
        level = DiagnosticStatus.WARN if stats["failed"] and stats["last failure"] != "-" else DiagnosticStatus.OK
        message = DiagnosticArray()
        message.header.stamp.sec, message.header.stamp.nanosec = ns_to_stamp_fields(
            self.get_clock().now().nanoseconds).values()
        text = "planning" if level == DiagnosticStatus.OK else "the last plan failed"
        message.status = [DiagnosticStatus(level=level, name=f"{self.get_fully_qualified_name()}: visual MPC",
                                           message=text, values=[KeyValue(key=k, value=str(v))
                                                                 for k, v in stats.items()])]
        self.diagnostics_pub.publish(message)

    # -- the predictor's service ---------------------------------------------------------------
    def call(self, request, stop: threading.Event):
        """The predictor's answer; ``Stopped`` on a stop request, ``Interrupted`` when it does not answer in time
        or refuses for time, InputError for any other refusal."""
        answered = threading.Event()
        future = self.client.call_async(request)
        future.add_done_callback(lambda _: answered.set())
        deadline = time.monotonic() + self.timeout
        while not answered.wait(0.05):
            if stop.is_set() or time.monotonic() > deadline:
                self.client.remove_pending_request(future)
                if stop.is_set():
                    raise Stopped("stopped")
                raise Interrupted(f"the predictor did not answer within {self.timeout:g} s")
        response = future.result()
        if not response.success:
            raise (Interrupted if response.over_budget else InputError)(f"the predictor refused: {response.message}")
        return response

    def _request(self, goal: PixelGoal, candidates: int) -> PredictActions.Request:
        request = PredictActions.Request()
        request.num_candidates, request.horizon = int(candidates), int(self.mpc.horizon)
        request.designated_pixels, request.goal_pixels = goal.designated_pixels, goal.goal_pixels
        request.num_samples, request.worst_fraction = self.planner.model_samples, self.planner.worst_fraction
        return request

    def estimate(self, goal: PixelGoal, candidates: int, stop: threading.Event) -> tuple[float, float]:
        """(seconds per candidate now, the predictor's budget per call) for a call of ``candidates``."""
        request = self._request(goal, candidates)
        request.estimate_only = True
        response = self.call(request, stop)
        return response.estimated_seconds / candidates, response.max_request_seconds

    def score(self, actions: np.ndarray, goal: PixelGoal, stop: threading.Event) -> np.ndarray:
        """Costs of (N, T, 5) candidates, in as many calls as the predictor's budget per call needs."""
        per, budget = self.estimate(goal, len(actions), stop)
        size = max(1, int(CALL_SHARE * budget / per)) if per > 0 else len(actions)
        costs = []
        for part in np.array_split(actions, -(-len(actions) // size)):
            request = self._request(goal, len(part))
            request.actions = array.array("f", part.astype(np.float32).tobytes())
            costs.append(np.asarray(self.call(request, stop).costs, dtype=np.float64))
        return np.concatenate(costs)

    # -- planning ----------------------------------------------------------------------------
    def plan_once(self, stop: threading.Event) -> list[np.ndarray]:
        """One CEM plan from the latest pose and goal, within ``plan_seconds``: the actions to execute now."""
        with self.lock:
            pose, goal = self.pose, self.goal
        start = self.commanded if self.commanded is not None else pose_message_to_vector(pose, "the gripper pose")
        budget = PlanBudget(self.own.plan_seconds, self.planner.samples,
                            min(self.planner.samples, 2 * self.planner.elites),
                            lambda n: self.estimate(goal, n, stop)[0])
        step = self.mpc.plan(start, lambda actions: self.score(actions, goal, stop), budget)
        self.mpc.executed(self.execute_steps)
        sized = " + ".join(f"{n}" for n in step.cem.samples)
        why = (f"; over plan_seconds={self.own.plan_seconds:g} with the fewest samples" if budget.late
               else f"; {step.cem.interrupted}" if step.cem.interrupted else "")
        self.get_logger().info(f"planned in {step.seconds:.2f} s (CEM samples {sized}{why}), cost {step.cost:.3f}")
        with self.lock:
            self.stats.update({"plans": self.stats["plans"] + 1, "last plan s": f"{step.seconds:.2f}",
                               "last plan": f"samples {sized}{why}", "last failure": "-"})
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
                    except Stopped:
                        break
                    except InputError as error:
                        self.get_logger().warning(f"no plan: {error}", throttle_duration_sec=5.0)
                        with self.lock:
                            self.stats.update({"failed": self.stats["failed"] + 1, "last failure": str(error)})
                        stop.wait(RETRY_S)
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
    return run_node(PlannerNode, "planner", work=PlannerNode.run, args=args)
