"""`ros2 run vidpred_ros bench_service`: service latency against the pure model time, as JSON.

Publishes a camera (its size, reliability and rate chosen; rgb8) and poses to a
running predictor, then times ``~/predict`` calls from this separate client for
each candidate count. The overhead is what the call costs beyond the rollout
itself: messages, validation, conversion and transport. ``--soak SECONDS`` or
``--calls N`` instead calls back to back and counts the answers and refusals,
beside the camera rate the predictor's ``/diagnostics`` says it receives, second
by second. ``--hogs N`` runs N busy processes beside both (a robot computer is
never quiet). The camera's process uses the shipped Fast DDS profile for large
images, as a driver of a large camera should (``--camera-profile ""``: Fast
DDS's defaults). Every figure names the camera's size, reliability, rate and
profile.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Image

from vidpred_ros import assets
from vidpred_ros.cpu_load import CPUHogs
from vidpred_ros.ros.conversions import image_message, pose_message, set_header
from vidpred_ros.ros.runner import Spinner
from vidpred_ros.ros.subscriptions import POLICIES
from vidpred_ros.srv import PredictActions
from vidpred_ros.topics import Topics
from vidpred_ros.typed_json import to_text

TOPICS = Topics()
CALL_TIMEOUT_S = 120.0


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    reliability: str
    rate_hz: float
    fastdds_profile: str

    def describe(self) -> dict:
        return {"camera_size": [self.width, self.height], "camera_reliability": self.reliability,
                "camera_hz": self.rate_hz, "camera_fastdds_profile": self.fastdds_profile or None}


class Sensors:
    """A camera with the measured and commanded poses, as the simulated robot publishes them, in a thread;
    and the predictor's /diagnostics as they come."""

    def __init__(self, node: Node, camera: Camera):
        self.node, self.camera = node, camera
        self.images = node.create_publisher(Image, TOPICS.image,
                                            QoSProfile(depth=5, reliability=POLICIES[camera.reliability]))
        self.poses = node.create_publisher(PoseStamped, TOPICS.pose, qos_profile_sensor_data)
        self.commands = node.create_publisher(PoseStamped, TOPICS.command, qos_profile_sensor_data)
        self.diagnostics: list[dict[str, str]] = []
        node.create_subscription(DiagnosticArray, TOPICS.diagnostics, self.on_diagnostics, 10)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.publish, daemon=True)

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        self.diagnostics += [{kv.key: kv.value for kv in s.values} for s in msg.status
                             if s.name.endswith("prediction service")]

    def publish(self) -> None:
        # Built once; only the stamps change (a 640x480 image is 0.9 MB to fill and copy).
        image = image_message(np.full((self.camera.height, self.camera.width, 3), 128, dtype=np.uint8), 0,
                              TOPICS.camera_frame)
        pose = pose_message(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), 0, TOPICS.base_frame)
        tick = time.monotonic()
        while not self.stop.is_set():
            stamp = self.node.get_clock().now().nanoseconds
            set_header(image, stamp, TOPICS.camera_frame)
            set_header(pose, stamp, TOPICS.base_frame)
            self.images.publish(image)
            self.poses.publish(pose)
            self.commands.publish(pose)
            tick += 1 / self.camera.rate_hz
            time.sleep(max(0.0, tick - time.monotonic()))

    def wait_for_context(self, timeout_s: float = 60.0) -> None:
        """Until the predictor has formed a context for three seconds running (its 2 s rate window full of
        this camera), so that a soak measures the node, not the camera starting."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if len(self.diagnostics) >= 3 and all(d.get("context") == "ok" for d in self.diagnostics[-3:]):
                return
            time.sleep(0.1)

    def received(self, since: int = 0) -> dict:
        """The camera rate the predictor received, second by second from diagnostics ``since`` on, beside the
        rate the frames' stamps say were sent (a starved sender sends fewer)."""
        seconds = [d for d in self.diagnostics[since:] if "camera received Hz" in d]
        rates = [float(d["camera received Hz"]) for d in seconds]
        stamped = [float(d["camera stamped Hz"]) for d in seconds if d.get("camera stamped Hz", "-") != "-"]
        return {"camera_received_hz": rates, "camera_stamped_hz_min": min(stamped, default=None),
                "camera_received_hz_min": min(rates, default=None),
                "camera_received_hz_median": statistics.median(rates) if rates else None,
                "received_share_min": min(rates) / self.camera.rate_hz if rates else None,
                "seconds_without_a_context": sum(d.get("context", "ok") != "ok" for d in self.diagnostics[since:])}


def request_for(count: int, horizon: int, return_frames: bool = False) -> PredictActions.Request:
    request = PredictActions.Request()
    request.actions = np.zeros(count * horizon * 5, dtype=np.float32).tolist()
    request.num_candidates, request.horizon, request.return_frames = count, horizon, return_frames
    return request


def back_to_back(client, node: Node, sensors: Sensors, count: int, horizon: int, seconds: float | None = None,
                 calls: int | None = None) -> dict:
    """Calls one after the other, for ``seconds`` or ``calls``: how many are answered, what the refusals say,
    how old the contexts were when the requests went out, and the camera rate received meanwhile."""
    request = request_for(count, horizon)
    made, refusals, lags, durations = 0, [], [], []
    first_diagnostic = len(sensors.diagnostics)
    end = time.monotonic() + (seconds if seconds is not None else float("inf"))
    while time.monotonic() < end and (calls is None or made < calls):
        sent = node.get_clock().now().nanoseconds
        start = time.perf_counter()
        answer = client.call(request, timeout_sec=CALL_TIMEOUT_S)
        durations.append(time.perf_counter() - start)
        made += 1
        if answer is None or not answer.success:
            refusals.append(f"no answer within {CALL_TIMEOUT_S:.0f} s" if answer is None else answer.message)
            continue
        stamp = answer.context_stamp.sec * 10**9 + answer.context_stamp.nanosec
        lags.append((sent - stamp) / 1e9)  # how old the context was when the request went out
    time.sleep(1.1)  # one more /diagnostics of the predictor
    return {"seconds": seconds, "candidates": count, "horizon": horizon, "calls": made,
            "answered": made - len(refusals), "failures": len(refusals), "refusals": refusals[:100],
            "call_s_median": statistics.median(durations),
            "context_age_s_max": max(lags) if lags else None,
            "context_age_s_median": statistics.median(lags) if lags else None,
            **sensors.received(first_diagnostic),
            "predictor_diagnostics": sensors.diagnostics[-1] if sensors.diagnostics else {}}


def latencies(client, count: int, horizon: int, repeats: int, return_frames: bool) -> dict:
    """Median latency of ``repeats`` calls (after one warm-up call) against the node's own timings."""
    request = request_for(count, horizon, return_frames)
    latency, model, inside = [], [], []
    for repeat in range(repeats + 1):
        start = time.perf_counter()
        answer = client.call(request, timeout_sec=CALL_TIMEOUT_S)
        elapsed = time.perf_counter() - start
        if answer is None or not answer.success:
            raise RuntimeError(f"call failed: {'no answer' if answer is None else answer.message}")
        if repeat:
            latency.append(elapsed)
            model.append(answer.model_seconds)
            inside.append(answer.total_seconds)
    median, pure = statistics.median(latency), statistics.median(model)
    return {"candidates": count, "horizon": horizon, "latency_s": median, "model_s": pure,
            "in_node_s": statistics.median(inside), "overhead_fraction": (median - pure) / pure}


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--service", default=TOPICS.predict, help="the predictor's service")
    parser.add_argument("--candidates", default="1,10,100", help="candidate counts, comma-separated")
    parser.add_argument("--horizon", type=int, default=10, help="steps per candidate")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per candidate count")
    parser.add_argument("--return-frames", action="store_true", help="ask for the predicted frames too")
    parser.add_argument("--soak", type=float, default=0.0,
                        help="instead: call back to back for this many seconds with the largest --candidates")
    parser.add_argument("--calls", type=int, default=0,
                        help="instead: this many calls back to back with the largest --candidates")
    parser.add_argument("--camera-size", default="640x480", help="WIDTHxHEIGHT of the rgb8 camera images")
    parser.add_argument("--camera-reliability", choices=sorted(POLICIES), default="reliable",
                        help="how the camera publishes (drivers differ)")
    parser.add_argument("--camera-rate", type=float, default=30.0, help="camera frames per second")
    parser.add_argument("--camera-profile", default=str(assets.CONFIG / "fastdds_large_images.xml"),
                        help="Fast DDS profile of this process (the camera's side), as a large camera's driver "
                             "should have it (docs/ros.md, \"Large images\"); empty: Fast DDS's defaults (images "
                             "over 0.5 MB then go over UDP, and frames are lost when the machine is busy)")
    parser.add_argument("--hogs", type=int, default=0, help="busy processes beside the node and this client")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse(rclpy.utilities.remove_ros_args(argv if argv is not None else sys.argv)[1:])
    width, height = (int(v) for v in args.camera_size.lower().split("x"))
    camera = Camera(width, height, args.camera_reliability, args.camera_rate, args.camera_profile)
    if args.camera_profile:  # read by Fast DDS when the participant is made
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = args.camera_profile
    # No rclpy signal handler: it would shut the context down under the threads below, leaving a call
    # waiting forever; Ctrl-C raises KeyboardInterrupt here instead, and SIGTERM ends the process.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("predictor_bench")
    client = node.create_client(PredictActions, args.service)
    sensors = Sensors(node, camera)
    spinner = Spinner(node)
    sensors.thread.start()
    hogs = CPUHogs(args.hogs)
    results = []
    try:
        if not client.wait_for_service(timeout_sec=90.0):
            print(f"no service {args.service}", file=sys.stderr)
            return 1
        if args.hogs:
            hogs.start()
        sensors.wait_for_context()
        counts = [int(c) for c in args.candidates.split(",")]
        if args.soak or args.calls:
            results.append(back_to_back(client, node, sensors, max(counts), args.horizon, args.soak or None,
                                        args.calls or None))
        else:
            results = [latencies(client, count, args.horizon, args.repeats, args.return_frames) for count in counts]
    except RuntimeError as error:
        print(error, file=sys.stderr)
        return 1
    finally:
        hogs.stop()
        # Both threads end before the node goes: a publish racing destroy_node aborted the process.
        sensors.stop.set()
        sensors.thread.join()
        spinner.stop()
        node.destroy_node()
        rclpy.shutdown()
    print(to_text({"service": args.service, "return_frames": args.return_frames, **camera.describe(),
                      "hogs": args.hogs, "results": [{**camera.describe(), **r} for r in results]}))
    return 0
