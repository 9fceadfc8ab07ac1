"""The predictor node serving a TF-based arm for real under rclpy (skipped where ROS 2 is absent).

A peer publishes what such a robot's drivers do: /tf_static (latched), /tf at 100 Hz, a 30 Hz
CompressedImage camera, no command stream; the node, given the tf_arm layout, builds its context
from the composed chain and answers ~/predict.
"""

import io
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

rclpy = pytest.importorskip("rclpy")
srv = pytest.importorskip("vidpred_ros.srv", reason="the interfaces are not built (colcon, or vidpred ros build)")

from geometry_msgs.msg import TransformStamped
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CompressedImage
from tf2_msgs.msg import TFMessage

from vidpred_ros.model import ModelConfig, build_model
from vidpred_ros.model.checkpoint import save_checkpoint
from vidpred_ros.ros.conversions import set_header

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros_nodes import served

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
CAMERA = "/arm/camera/compressed"


def transform(stamp: int, parent: str, child: str, x: float) -> TransformStamped:
    t = TransformStamped()
    set_header(t, stamp, parent)
    t.child_frame_id = child
    t.transform.translation.x = x
    t.transform.rotation.x, t.transform.rotation.w = 1.0, 0.0  # pointing down
    return t


def test_tf_mapping_under_rclpy(tmp_path: Path) -> None:
    checkpoint = tmp_path / "model.safetensors"
    pose = ("x", "y", "z", "pitch", "yaw")
    save_checkpoint(checkpoint, build_model(ModelConfig.for_name("cdna", "small", state_names=pose, action_names=pose)))
    mapping = tmp_path / "arm.yaml"
    mapping.write_text(f"camera: {{topic: {CAMERA}, type: sensor_msgs/msg/CompressedImage}}\n"
                       "state: {source: tf, parent: base_link, child: tool0}\naction: {source: next_state}\n")
    with served(checkpoint, [Parameter("robot", value=str(mapping))], domain=60, peer_name="arm_driver") as \
            (node, peer):
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        static = peer.create_publisher(TFMessage, "/tf_static", latched)
        dynamic = peer.create_publisher(TFMessage, "/tf", 100)
        camera = peer.create_publisher(CompressedImage, CAMERA, qos_profile_sensor_data)
        buffer = io.BytesIO()
        Image.fromarray(np.full((64, 80, 3), 120, np.uint8)).save(buffer, format="JPEG")
        jpeg = buffer.getvalue()
        static.publish(TFMessage(transforms=[transform(0, "base_link", "shoulder", 0.1)]))
        start = peer.get_clock().now().nanoseconds
        for k in range(60):  # 0.6 s: /tf at 100 Hz, the camera every third tick
            now = start + k * 10_000_000
            dynamic.publish(TFMessage(transforms=[transform(now, "shoulder", "tool0", 0.3 + 0.001 * k)]))
            if k % 3 == 0:
                image = CompressedImage(format="jpeg", data=jpeg)
                set_header(image, now, "camera")
                camera.publish(image)
            time.sleep(0.01)
        client = peer.create_client(srv.PredictActions, "/predictor/predict")
        assert client.wait_for_service(timeout_sec=20.0)
        request = srv.PredictActions.Request()
        request.actions, request.num_candidates, request.horizon = [0.4, 0.0, 0.1, 1.57, 0.0] * 2, 2, 1
        future = client.call_async(request)
        deadline = time.time() + 60
        while not future.done() and time.time() < deadline:
            time.sleep(0.02)
        answer = future.result()
        assert answer.success, answer.message
        assert len(answer.states) == 2 * 5 and answer.sync_error_ms <= 30.0
        # A mapping of another layout than the model's is refused at start-up, naming both.
        joints = tmp_path / "joints.yaml"
        joints.write_text(f"camera: {{topic: {CAMERA}, type: sensor_msgs/msg/CompressedImage}}\n"
                          "state: {source: joints, topic: /joint_states, joints: [a, b]}\n"
                          "action: {source: next_state}\n")
        from vidpred_ros.errors import InputError
        expected = r"takes states \['x', 'y', 'z', 'pitch', 'yaw'\].*gives states \['a', 'b'\]"
        from vidpred_ros.ros.predictor_node import PredictorNode
        with pytest.raises(InputError, match=expected):
            PredictorNode(context=node.context, parameter_overrides=[Parameter("model", value=str(checkpoint)),
                                                                Parameter("robot", value=str(joints))])
