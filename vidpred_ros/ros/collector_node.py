"""The collector node: random pushes on a robot, each recorded as a rosbag2 (``collect/collector.py``).

| topic | type | |
|---|---|---|
| ``Topics.pose`` (sub) | geometry_msgs/PoseStamped | the measured tool, where travel starts and a hold stays |
| ``Topics.target`` (pub) | geometry_msgs/PoseStamped | where the tool goes, ``rate_hz`` times a second |
| the mapping's topics (sub) | their types | recorded as they arrive, serialized |
| ``Topics.events`` (pub) | std_msgs/String, JSON | push start and end, for a `ros2 bag record` run beside it |
| ``~/pause`` (sub) | std_msgs/Bool | true: hold the arm (a push under way is abandoned); false: go on |
| ``/diagnostics`` (pub) | diagnostic_msgs/DiagnosticArray | episodes, pushes per hour, state, once a second |

Parameters: ``CollectorOptions``. On Ctrl-C (or after ``episodes``) the arm is
held where it is and the push under way, if any, leaves no bag.
"""

from __future__ import annotations

import importlib
import threading
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import Bool, String

from vidpred_ros.collect.collector import (
    CollectorOptions,
    EpisodeRecorder,
    PushCollector,
    event_text,
    recorded_topics,
)
from vidpred_ros.robot.mapping import RobotMapping
from vidpred_ros.robot.messages import pose_to_arrays
from vidpred_ros.ros.conversions import pose_message
from vidpred_ros.ros.parameters import declare_options
from vidpred_ros.ros.runner import run_node
from vidpred_ros.topics import Topics

TOPICS = Topics()


def message_class(msgtype: str) -> type:
    """The rclpy message class of a type name such as ``sensor_msgs/msg/Image``."""
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class CollectorNode(Node):
    def __init__(self, **node_options) -> None:
        """``node_options`` go to rclpy's Node (e.g. context, parameter_overrides for tests)."""
        super().__init__("collector", **node_options)
        self.options: CollectorOptions = declare_options(self, CollectorOptions)
        mapping = RobotMapping.load(self.options.robot)
        topics = recorded_topics(mapping)
        self.recorder = None
        first = 0
        if self.options.output_dir:
            self.recorder = EpisodeRecorder(Path(self.options.output_dir), topics, mapping.events,
                                            self.options.compress)
            first = self.recorder.next_index()
        self.collector = PushCollector(self.options, first)
        self.lock = threading.Lock()
        self.pose: PoseStamped | None = None
        self.started = time.monotonic()
        self.last_episode = "-"

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(PoseStamped, TOPICS.pose, self.on_pose, qos_profile_sensor_data)
        self.create_subscription(Bool, "~/pause", self.on_pause, reliable)
        if self.recorder is not None:
            for topic, msgtype in topics.items():
                if topic == mapping.events:
                    continue  # written by the recorder itself, with the push's stamps
                qos = latched if topic == "/tf_static" else qos_profile_sensor_data
                self.create_subscription(message_class(msgtype), topic,
                                         lambda data, topic=topic: self.on_message(topic, data), qos, raw=True)
        self.target_pub = self.create_publisher(PoseStamped, TOPICS.target, reliable)
        self.events_pub = self.create_publisher(String, mapping.events or TOPICS.events, reliable)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, TOPICS.diagnostics, 10)
        self.create_timer(1.0 / self.options.rate_hz, self.on_tick)
        self.create_timer(1.0, self.publish_diagnostics)
        where = f"into {self.options.output_dir} from episode {first}" if self.recorder else \
            "without recording (push events for `ros2 bag record`)"
        self.get_logger().info(f"collecting {self.options.episodes or 'unlimited'} pushes {where}, "
                               f"box {self.options.workspace_low} - {self.options.workspace_high}, "
                               f"at most {self.options.max_speed:g} m/s")

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def on_pose(self, msg: PoseStamped) -> None:
        with self.lock:
            self.pose = msg

    def on_message(self, topic: str, data: bytes) -> None:
        with self.lock:
            if self.recorder is not None:
                self.recorder.write(topic, data, self.now_ns())

    def on_pause(self, msg: Bool) -> None:
        with self.lock:
            if self.pose is None:
                return
            if msg.data and not self.collector.paused:
                abandoned = self.collector.recording
                self.collector.pause(pose_to_arrays(self.pose)[0])
                if self.recorder is not None:
                    self.recorder.abandon()
                self.get_logger().info(f"paused{'; the push under way is collected again' if abandoned else ''}")
            elif not msg.data and self.collector.paused:
                self.collector.resume()
                self.get_logger().info("resumed")

    def on_tick(self) -> None:
        with self.lock:
            if self.pose is None:
                self.get_logger().info(f"waiting for the tool pose on {TOPICS.pose}", throttle_duration_sec=5.0)
                return
            position, orientation = pose_to_arrays(self.pose)
            frame_id = self.pose.header.frame_id
            step = self.collector.step(position)
            stamp = self.now_ns()
            self.target_pub.publish(pose_message(step.target, orientation, stamp, frame_id))
            if step.event is None:
                return
            fields = {"push": step.episode, "motion": step.motion}
            self.events_pub.publish(String(data=event_text(step.event, stamp, fields)))
            if self.recorder is None:
                return
            if step.event == "start":
                self.recorder.start(step.episode)
            self.recorder.event(step.event, stamp, fields)
            if step.event == "end":
                self.last_episode = str(self.recorder.finish())
                self.get_logger().info(f"recorded {self.last_episode} ({step.motion}); "
                                       f"{self.collector.done} this run, {self.pushes_per_hour():.0f} per hour")

    def pushes_per_hour(self) -> float:
        return 3600.0 * self.collector.done / max(time.monotonic() - self.started, 1e-9)

    def publish_diagnostics(self) -> None:
        with self.lock:
            c = self.collector
            state = "paused" if c.paused else "done" if c.finished else c.phase
            values = {"state": state, "episode": str(c.episode), "pushes this run": str(c.done),
                      "pushes per hour": f"{self.pushes_per_hour():.0f}", "last episode": self.last_episode}
        message = DiagnosticArray()
        message.header.stamp = self.get_clock().now().to_msg()
        level = DiagnosticStatus.WARN if state == "paused" else DiagnosticStatus.OK
        message.status = [DiagnosticStatus(level=level, name=f"{self.get_fully_qualified_name()}: collection",
                                           message=state, hardware_id="",
                                           values=[KeyValue(key=k, value=v) for k, v in values.items()])]
        self.diagnostics_pub.publish(message)

    def finished(self) -> bool:
        with self.lock:
            return self.collector.finished

    def hold(self) -> None:
        """The arm stays where it is; the push under way leaves no bag."""
        with self.lock:
            if self.recorder is not None:
                self.recorder.abandon()
            if self.pose is not None:
                position, orientation = pose_to_arrays(self.pose)
                self.collector.pause(position)
                self.target_pub.publish(pose_message(position, orientation, self.now_ns(),
                                                     self.pose.header.frame_id))

    def destroy_node(self) -> None:
        self.hold()
        super().destroy_node()


def collect_until_done(node: CollectorNode, stop: threading.Event) -> None:
    while not stop.is_set() and not node.finished():
        stop.wait(0.1)
    if node.finished():
        node.get_logger().info(f"collected {node.collector.done} pushes; holding the arm")


def main(args: list[str] | None = None) -> int:
    return run_node(CollectorNode, "collector", work=collect_until_done, args=args)
