"""A subscription whose reliability follows what its publishers offer.

A best-effort subscription hears every publisher, but a reliable publisher then
sends it best effort too, and over Fast DDS (Jazzy's default middleware) large
samples sent best effort are mostly lost: a 640x480 rgb8 camera at 30 Hz arrives
at 6-9 frames/s (docs/ros.md). So, as rosbag2's recorder adapts its QoS to the
offers it sees, ``auto`` subscribes best effort until publishers appear, reliable
once all of them offer it, and re-subscribes when ``check`` (called every second)
finds the publishers changed. ``reliable`` or ``best_effort`` force one.
"""

from __future__ import annotations

from collections.abc import Callable

from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

POLICIES = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}


class MatchedSubscription:
    def __init__(self, node: Node, msgtype, topic: str, callback: Callable, callback_group, reliability: str = "auto",
                 depth: int = 5):
        if reliability not in ("auto", *POLICIES):
            raise ValueError(f"reliability must be auto, reliable or best_effort, got {reliability!r}")
        self.node, self.msgtype, self.callback, self.group = node, msgtype, callback, callback_group
        self.mode, self.depth = reliability, depth
        self.subscription = None
        self.topic = topic
        self.policy = ReliabilityPolicy.BEST_EFFORT if reliability == "auto" else POLICIES[reliability]
        self._subscribe()
        self.topic = self.subscription.topic_name  # resolved: remaps and namespaces applied
        self.check()

    def _subscribe(self) -> None:
        if self.subscription is not None:
            self.node.destroy_subscription(self.subscription)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.depth, reliability=self.policy)
        self.subscription = self.node.create_subscription(self.msgtype, self.topic, self.callback, qos,
                                                          callback_group=self.group)

    def offered(self) -> list[ReliabilityPolicy]:
        return [info.qos_profile.reliability for info in self.node.get_publishers_info_by_topic(self.topic)]

    def check(self) -> None:
        """Re-subscribe if the publishers now call for the other reliability (``auto`` only)."""
        if self.mode != "auto":
            return
        offered = self.offered()
        wanted = ReliabilityPolicy.RELIABLE if offered and all(p == ReliabilityPolicy.RELIABLE for p in offered) \
            else ReliabilityPolicy.BEST_EFFORT
        if wanted != self.policy:
            self.policy = wanted
            self._subscribe()
            self.node.get_logger().info(f"{self.topic}: {len(offered)} publisher(s) offer "
                                        f"{', '.join(sorted({p.name.lower() for p in offered}))}; "
                                        f"subscribed {self.describe()}")

    def describe(self) -> str:
        return "reliable" if self.policy == ReliabilityPolicy.RELIABLE else "best effort"
