"""The predictor node: camera and gripper pose in, candidate actions through ~/predict, predictions out.

Thin by design: it translates messages and parameters, and calls the ROS-free
core (``vidpred_ros.serve``). The sensors and the service spin in two
single-threaded executors, so images and poses keep arriving while a prediction
runs: the node's subscriptions in one thread, the service on a helper node
(``service_node``, answering at ``<node>/predict``) in the thread that loaded the
model, since every torch operator runs best in that one thread (docs/ros.md,
"Threads"); between requests that thread also re-measures the machine for the
time budget.

Subscriptions follow the robot mapping (parameter ``robot``, ``robot.mapping``): the
camera (Image or CompressedImage), reliable or best effort as its publishers
offer (``ros/subscriptions.py``), and the state and action streams (PoseStamped,
/tf + /tf_static, or JointState), best effort except the latched /tf_static;
remap them as usual. Parameters: ``vidpred_ros.serve.core.ServeOptions``.
Published, reliable: ``~/prediction/frames`` (one Image per predicted step of
candidate 0), ``~/prediction/masks`` (its background mask, mono8) and
``~/prediction/mosaic`` (the whole predicted sequence side by side, over its
background masks); ``/diagnostics`` once a second (``serve/status.py``).
"""

from __future__ import annotations

import array
import dataclasses
import functools
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from sensor_msgs.msg import CompressedImage, Image, JointState
from tf2_msgs.msg import TFMessage

from vidpred_ros import assets
from vidpred_ros.errors import InputError
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.robot.mapping import TF_TOPICS, RobotMapping
from vidpred_ros.robot.messages import (
    image_to_rgb,
    message_to_rgb,
    ns_to_stamp_fields,
    stamp_to_ns,
)
from vidpred_ros.robot.preprocess import model_to_camera_pixels, unit_to_uint8
from vidpred_ros.robot.streams import RobotStreams
from vidpred_ros.robot.vectors import pose_message_to_vector
from vidpred_ros.ros.conversions import image_message
from vidpred_ros.ros.parameters import declare_options
from vidpred_ros.ros.runner import run_node
from vidpred_ros.ros.subscriptions import MatchedSubscription
from vidpred_ros.serve.context import Context, ContextBuffer, explicit_context
from vidpred_ros.serve.core import (
    OverBudget,
    PredictorCore,
    PredictRequest,
    ServeOptions,
)
from vidpred_ros.serve.goals import CameraGoal
from vidpred_ros.serve.status import CallStats, predictor_status
from vidpred_ros.srv import PredictActions
from vidpred_ros.topics import Topics

TOPICS = Topics()
#: Sensor messages each subscription keeps for its callback: a second of a 30 Hz camera, so that a sensor
#: thread kept from the CPU for a moment (a busy machine) takes the frames late instead of losing them.
SENSOR_QUEUE = 30

#: The message classes a robot mapping may name.
MESSAGE_TYPES = {"sensor_msgs/msg/Image": Image, "sensor_msgs/msg/CompressedImage": CompressedImage,
                 "geometry_msgs/msg/PoseStamped": PoseStamped, "sensor_msgs/msg/JointState": JointState,
                 "tf2_msgs/msg/TFMessage": TFMessage}


class PredictorNode(Node):
    def __init__(self, **node_options) -> None:
        """``node_options`` go to rclpy's Node (e.g. context, parameter_overrides for tests)."""
        super().__init__("predictor", **node_options)
        options: ServeOptions = declare_options(self, ServeOptions)
        checkpoint = assets.model_path(options.model)
        model = load_model(checkpoint)
        config = model.config
        self.mapping = RobotMapping.load(options.robot)
        self.mapping.check_vectors(config.state_names, config.action_names, config.state_dim, config.action_dim,
                                   f"model {checkpoint}")
        self.core = PredictorCore(model, options)
        self.period_ns = round(1e9 / config.frame_rate_hz)
        self.max_age_ns = round(options.context_max_age * 1e9)
        self.frame_id = options.frame_id
        self.lock = threading.Lock()
        self.calls = CallStats()
        warm = self.core.warm_up()
        self.served = {"model": f"{config.name}/{config.preset} ({checkpoint})", "device": options.device,
                       "precision": self.core.precision, "torch threads": str(self.core.threads)}

        camera = self.mapping.camera
        self.camera = MatchedSubscription(self, MESSAGE_TYPES[camera.type], camera.topic, self.on_image, None,
                                          options.camera_reliability, depth=SENSOR_QUEUE)
        streams = QoSProfile(depth=SENSOR_QUEUE, reliability=ReliabilityPolicy.BEST_EFFORT)
        # /tf_static is latched (transient local): a late subscriber still gets the fixed links.
        latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        #: The buffer's name of each stream subscribed to: as subscribed (remaps applied), so that the log,
        #: /diagnostics and every refusal name it so; the transform tree keeps its own names.
        self.stream_keys: dict[str, str] = {}
        for topic, msgtype in RobotStreams(self.mapping).topics().items():
            subscription = self.create_subscription(
                MESSAGE_TYPES[msgtype], topic, functools.partial(self.on_stream, topic),
                latched if topic == "/tf_static" else streams)
            self.stream_keys[topic] = topic if topic in TF_TOPICS else subscription.topic_name
        self.mapping = self.mapping.renamed({camera.topic: self.camera.topic, **self.stream_keys})
        self.buffer = ContextBuffer(self.mapping, config.context_frames, config.image_size, self.period_ns,
                                    options.window)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.frames_pub = self.create_publisher(Image, "~/prediction/frames", reliable)
        self.masks_pub = self.create_publisher(Image, "~/prediction/masks", reliable)
        self.mosaic_pub = self.create_publisher(Image, "~/prediction/mosaic", reliable)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, TOPICS.diagnostics, 10)
        self.create_timer(1.0, self.on_tick)
        # Not the command line's node name, remaps or parameters: those are the predictor's.
        self.service_node = Node(f"{self.get_name()}_service", namespace=self.get_namespace(),
                                 context=self.context, use_global_arguments=False, start_parameter_services=False)
        self.service_node.create_service(PredictActions, f"{self.get_fully_qualified_name()}/predict",
                                         self.on_predict)
        # In the service's thread, between requests: re-measure the machine when the estimate may be stale.
        self.service_node.create_timer(0.5, self.core.maintain)
        self.get_logger().info(f"serving {config.name}/{config.preset} from {checkpoint} on {options.device} "
                               f"({self.core.threads} torch threads; warm-up {warm:.2f} s); context "
                               f"{config.context_frames} frames at {config.frame_rate_hz:g} Hz; robot "
                               f"{self.mapping.name}: camera {self.camera.topic} ({self.camera.describe()}), "
                               f"state {self.mapping.state.describe()}, action {self.mapping.action.describe()}")

    # -- sensors -----------------------------------------------------------------------------
    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def on_image(self, msg) -> None:
        try:
            rgb = message_to_rgb(msg, self.mapping.camera.type)
            with self.lock:
                self.buffer.add_image(stamp_to_ns(msg.header.stamp), rgb, self.now_ns())
        except InputError as error:
            self.get_logger().warning(f"image dropped: {error}", throttle_duration_sec=5.0)

    def on_stream(self, topic: str, msg) -> None:
        try:
            with self.lock:
                self.buffer.add_stream(self.stream_keys[topic], msg, self.now_ns())
        except InputError as error:
            self.get_logger().warning(f"{topic} message dropped: {error}", throttle_duration_sec=5.0)

    def on_tick(self) -> None:
        """Once a second: follow the camera publishers' reliability, and publish /diagnostics."""
        self.camera.check()
        now = self.now_ns()
        with self.lock:
            status = predictor_status(self.buffer, self.calls, now, self.max_age_ns,
                                      {**self.served, "camera topic": self.camera.topic,
                                       "camera subscription": self.camera.describe()})
        message = DiagnosticArray()
        message.header.stamp.sec, message.header.stamp.nanosec = ns_to_stamp_fields(now).values()
        message.status = [DiagnosticStatus(
            level=bytes([status.level]), name=f"{self.get_fully_qualified_name()}: prediction service",
            message=status.message, hardware_id=self.served["device"],
            values=[KeyValue(key=k, value=v) for k, v in status.values.items()])]
        self.diagnostics_pub.publish(message)

    # -- service -----------------------------------------------------------------------------
    def _prediction_context(self, request) -> Context:
        if not request.context_images and not request.context_poses:
            now = self.now_ns()
            with self.lock:
                return self.buffer.context(now, self.max_age_ns)
        config = self.core.config
        context_frames = config.context_frames
        if self.mapping.state.source == "joints":
            raise InputError("an explicit context takes poses, but this robot's state is joint positions; "
                             "leave context_images and context_poses empty to use the live context")
        if len(request.context_images) != context_frames or len(request.context_poses) != context_frames:
            raise InputError(f"explicit context needs {context_frames} context_images and {context_frames} "
                             f"context_poses, got "
                             f"{len(request.context_images)} and {len(request.context_poses)}")
        actions = np.frombuffer(request.context_actions, dtype=np.float32) if len(request.context_actions) else None
        if actions is not None and actions.size != (context_frames - 1) * config.action_dim:
            raise InputError(f"context_actions has {actions.size} values, expected (K-1) x A = "
                             f"{context_frames - 1} x {config.action_dim}")
        return explicit_context([image_to_rgb(m) for m in request.context_images],
                                [stamp_to_ns(m.header.stamp) for m in request.context_images],
                                np.stack([pose_message_to_vector(m, f"context_poses[{i}].pose")
                                          for i, m in enumerate(request.context_poses)]), actions,
                                config.image_size, self.period_ns, self.buffer.window.tolerance_ns,
                                self.now_ns(), self.max_age_ns)

    def on_predict(self, request, response):
        start = time.perf_counter()
        response.num_candidates, response.horizon = request.num_candidates, request.horizon
        response.max_request_seconds = self.core.options.max_request_seconds
        try:
            # The request is checked on its own first: a bad one gets its own error whatever the sensors do.
            goal = CameraGoal.parse(np.asarray(request.designated_pixels, np.float32),
                                    np.asarray(request.goal_pixels, np.float32),
                                    image_to_rgb(request.goal_image) if request.goal_image.height else None,
                                    np.asarray(request.step_weights, np.float32),
                                    self.core.options.max_designated_pixels)
            predict = PredictRequest(
                np.frombuffer(request.actions, dtype=np.float32), int(request.num_candidates), int(request.horizon),
                return_frames=request.return_frames or request.publish, return_masks=request.return_masks,
                return_step_costs=request.return_step_costs, masks_uint8=request.masks_uint8,
                num_samples=max(1, int(request.num_samples)), worst_fraction=float(request.worst_fraction) or 1.0,
                seed=int(request.seed))
            pixels = len(goal.designated_pixels) if goal is not None else 0
            response.estimated_seconds = self.core.estimate(predict, pixels)
            if not request.estimate_only:
                self.core.validate(predict, pixels=pixels)
                self._answer(request, response, predict, goal)
            response.success, response.message = True, ""
        except InputError as error:
            response.success, response.message = False, str(error)
            response.over_budget = isinstance(error, OverBudget)
        except Exception as error:  # the node stays up whatever a request does
            self.get_logger().error(f"prediction failed: {type(error).__name__}: {error}")
            response.success, response.message = False, f"internal error: {type(error).__name__}: {error}"
        response.total_seconds = time.perf_counter() - start
        if not (request.estimate_only and response.success):  # an estimate is not a call to count
            with self.lock:
                self.calls.record(response.success, response.total_seconds, response.model_seconds,
                                  response.message)
        return response

    def _answer(self, request, response, predict: PredictRequest, goal: CameraGoal | None) -> None:
        """Imagine the request from its context and fill the response."""
        config = self.core.config
        context = self._prediction_context(request)
        if goal is not None:
            predict = dataclasses.replace(predict, goal=goal.in_model(context.camera_size, config.image_size))
        result = self.core.predict(context, predict)
        response.image_size, response.state_dim = config.image_size, config.state_dim
        response.num_masks = int(getattr(self.core.model, "num_masks", 0))
        response.num_samples = result.samples
        if request.return_frames:
            response.frames = result.frames.tobytes()
        if result.masks is not None and request.masks_uint8:
            response.masks_uint8 = result.masks.tobytes()
        elif result.masks is not None:
            response.masks = array.array("f", result.masks.tobytes())
        response.states = array.array("f", result.states.tobytes())
        if result.costs is not None:
            response.costs = array.array("f", result.costs.tobytes())
            response.best_candidate = int(np.argmin(result.costs))
            response.sample_costs = array.array("f", result.sample_costs.tobytes())
        if result.step_costs is not None:
            response.step_costs = array.array("f", result.step_costs.tobytes())
        if result.pixel_positions is not None:
            camera = model_to_camera_pixels(result.pixel_positions, *context.camera_size, config.image_size)
            response.num_designated = int(result.pixel_positions.shape[2])
            response.pixel_positions = array.array("f", camera.astype(np.float32).tobytes())
        response.context_stamp.sec, response.context_stamp.nanosec = ns_to_stamp_fields(context.stamp_ns).values()
        response.sync_error_ms = float(context.sync_error_ms)
        response.model_seconds = result.model_seconds
        if request.publish:
            self._publish(result, context.stamp_ns)

    def destroy_node(self) -> None:
        self.service_node.destroy_node()
        super().destroy_node()

    def _publish(self, result, stamp_ns: int) -> None:
        frames = result.frames[0]  # candidate 0: (T, S, S, 3)
        masks = None
        if result.masks is not None:
            background = result.masks[0, :, 0]
            masks = background if background.dtype == np.uint8 else unit_to_uint8(background)
        for t, frame in enumerate(frames):
            stamp = stamp_ns + (t + 1) * self.period_ns
            self.frames_pub.publish(image_message(frame, stamp, self.frame_id))
            if masks is not None:
                self.masks_pub.publish(image_message(masks[t], stamp, self.frame_id))
        mosaic = np.concatenate(list(frames), axis=1)
        if masks is not None:
            mosaic = np.concatenate([mosaic, np.repeat(np.concatenate(list(masks), axis=1)[..., None], 3, 2)], axis=0)
        self.mosaic_pub.publish(image_message(mosaic, stamp_ns, self.frame_id))


def main(args: list[str] | None = None) -> int:
    return run_node(PredictorNode, "predictor", args=args, main_thread_node=lambda node: node.service_node,
                    interrupt=lambda node: node.core.stop())
