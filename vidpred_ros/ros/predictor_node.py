"""The predictor node: camera and gripper pose in, candidate actions through ~/predict, predictions out.

Thin by design: it translates messages and parameters, and calls the ROS-free
core (``vidpred_ros.serve``). Sensor callbacks and the service live in separate
callback groups under a MultiThreadedExecutor, so images and poses keep
arriving while a prediction runs.

Subscriptions follow the robot mapping (parameter ``robot``, ``data.robot``): the
camera (Image or CompressedImage), and the state and action streams
(PoseStamped, /tf + /tf_static, or JointState), all best effort except the
latched /tf_static; remap them as usual. Parameters:
``vidpred_ros.serve.core.ServeOptions``. Published, reliable:
``~/prediction/frames`` (one Image per predicted step of candidate 0),
``~/prediction/masks`` (its background mask, mono8) and ``~/prediction/mosaic``
(the whole predicted sequence side by side, over its background masks).
"""

from __future__ import annotations

import array
import functools
import threading
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from sensor_msgs.msg import CompressedImage, Image, JointState
from tf2_msgs.msg import TFMessage

from vidpred_ros import assets
from vidpred_ros.data.preprocess import model_to_camera_pixels, unit_to_uint8
from vidpred_ros.data.robot import RobotMapping
from vidpred_ros.data.vectors import pose_message_to_vector
from vidpred_ros.errors import InputError
from vidpred_ros.messages import (
    image_to_rgb,
    message_to_rgb,
    ns_to_stamp_fields,
    stamp_to_ns,
)
from vidpred_ros.model.checkpoint import load_model
from vidpred_ros.ros.conversions import image_message
from vidpred_ros.ros.parameters import declare_options
from vidpred_ros.ros.runner import run_node
from vidpred_ros.serve.context import Context, ContextBuffer, explicit_context
from vidpred_ros.serve.core import (
    PredictorCore,
    PredictRequest,
    ServeOptions,
    camera_goal,
)
from vidpred_ros.srv import PredictActions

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
        self.buffer = ContextBuffer(self.mapping, config.context_frames, config.image_size, self.period_ns,
                                    options.window)
        self.max_age_ns = round(options.context_max_age * 1e9)
        self.frame_id = options.frame_id
        self.lock = threading.Lock()
        warm = self.core.warm_up()

        sensors, service = MutuallyExclusiveCallbackGroup(), MutuallyExclusiveCallbackGroup()
        camera = self.mapping.camera
        self.create_subscription(MESSAGE_TYPES[camera.type], camera.topic, self.on_image, qos_profile_sensor_data,
                                 callback_group=sensors)
        # /tf_static is latched (transient local): a late subscriber still gets the fixed links.
        latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        for topic, msgtype in self.buffer.streams.topics().items():
            self.create_subscription(MESSAGE_TYPES[msgtype], topic, functools.partial(self.on_stream, topic),
                                     latched if topic == "/tf_static" else qos_profile_sensor_data,
                                     callback_group=sensors)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.frames_pub = self.create_publisher(Image, "~/prediction/frames", reliable)
        self.masks_pub = self.create_publisher(Image, "~/prediction/masks", reliable)
        self.mosaic_pub = self.create_publisher(Image, "~/prediction/mosaic", reliable)
        self.create_service(PredictActions, "~/predict", self.on_predict, callback_group=service)
        self.get_logger().info(f"serving {config.name}/{config.preset} from {checkpoint} on {options.device} "
                               f"(warm-up {warm:.2f} s); context {config.context_frames} frames "
                               f"at {config.frame_rate_hz:g} Hz; robot {self.mapping.name}: camera {camera.topic}, "
                               f"state {self.mapping.state.describe()}, action {self.mapping.action.describe()}")

    # -- sensors -----------------------------------------------------------------------------
    def on_image(self, msg) -> None:
        try:
            rgb = message_to_rgb(msg, self.mapping.camera.type)
            with self.lock:
                self.buffer.add_image(stamp_to_ns(msg.header.stamp), rgb)
        except InputError as error:
            self.get_logger().warning(f"image dropped: {error}", throttle_duration_sec=5.0)

    def on_stream(self, topic: str, msg) -> None:
        try:
            with self.lock:
                self.buffer.streams.add(topic, msg)
        except InputError as error:
            self.get_logger().warning(f"{topic} message dropped: {error}", throttle_duration_sec=5.0)

    # -- service -----------------------------------------------------------------------------
    def _prediction_context(self, request) -> Context:
        if not request.context_images and not request.context_poses:
            now = self.get_clock().now().nanoseconds
            with self.lock:
                return self.buffer.context(now, self.max_age_ns)
        config = self.core.config
        k = config.context_frames
        if self.mapping.state.source == "joints":
            raise InputError("an explicit context takes poses, but this robot's state is joint positions; "
                             "leave context_images and context_poses empty to use the live context")
        if len(request.context_images) != k or len(request.context_poses) != k:
            raise InputError(f"explicit context needs {k} context_images and {k} context_poses, got "
                             f"{len(request.context_images)} and {len(request.context_poses)}")
        actions = np.frombuffer(request.context_actions, dtype=np.float32) if len(request.context_actions) else None
        if actions is not None and actions.size != (k - 1) * config.action_dim:
            raise InputError(f"context_actions has {actions.size} values, expected (K-1) x A = "
                             f"{k - 1} x {config.action_dim}")
        return explicit_context([image_to_rgb(m) for m in request.context_images],
                                [stamp_to_ns(m.header.stamp) for m in request.context_images],
                                np.stack([pose_message_to_vector(m) for m in request.context_poses]), actions,
                                config.image_size, self.period_ns, self.buffer.window.tolerance_ns,
                                self.get_clock().now().nanoseconds, self.max_age_ns)

    def on_predict(self, request, response):
        start = time.perf_counter()
        try:
            context = self._prediction_context(request)
            config = self.core.config
            goal = camera_goal(np.asarray(request.designated_pixels, np.float32),
                               np.asarray(request.goal_pixels, np.float32),
                               image_to_rgb(request.goal_image) if request.goal_image.height else None,
                               np.asarray(request.step_weights, np.float32), context.camera_size, config.image_size)
            result = self.core.predict(context, PredictRequest(
                np.frombuffer(request.actions, dtype=np.float32), int(request.num_candidates), int(request.horizon),
                return_frames=request.return_frames or request.publish, return_masks=request.return_masks,
                goal=goal, return_step_costs=request.return_step_costs, masks_uint8=request.masks_uint8))
            response.num_candidates, response.horizon = request.num_candidates, request.horizon
            response.image_size, response.state_dim = config.image_size, config.state_dim
            response.num_masks = int(getattr(self.core.model, "num_masks", 0))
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
            response.success, response.message = True, ""
        except InputError as error:
            response.success, response.message = False, str(error)
        except Exception as error:  # the node stays up whatever a request does
            self.get_logger().error(f"prediction failed: {type(error).__name__}: {error}")
            response.success, response.message = False, f"internal error: {type(error).__name__}: {error}"
        response.total_seconds = time.perf_counter() - start
        return response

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
    return run_node(PredictorNode, "predictor", num_threads=3, args=args)
