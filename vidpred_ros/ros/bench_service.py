"""`ros2 run vidpred_ros bench_service`: service latency against the pure model time, as JSON.

Publishes a 30 Hz camera (its size and reliability chosen) and poses to a
running predictor, then times ``~/predict`` calls from this separate client for
each candidate count. The overhead is what the call costs beyond the rollout
itself: messages, validation, conversion and transport. ``--soak SECONDS`` or
``--calls N`` instead calls back to back and counts the answers and refusals,
beside what the predictor's ``/diagnostics`` says it receives.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import MultiThreadedExecutor
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Image

from vidpred_ros.ros.conversions import image_message, pose_message, set_header
from vidpred_ros.ros.runner import drain
from vidpred_ros.ros.subscriptions import POLICIES
from vidpred_ros.srv import PredictActions
from vidpred_ros.topics import Topics

TOPICS = Topics()
CALL_TIMEOUT_S = 120.0


def back_to_back(client, node, count: int, horizon: int, seconds: float | None = None,
                 calls: int | None = None) -> dict:
    """Calls one after the other, for ``seconds`` or ``calls``: how many are answered, what the refusals say,
    and how old the contexts were when the requests went out."""
    request = PredictActions.Request()
    request.actions = np.zeros(count * horizon * 5, dtype=np.float32).tolist()
    request.num_candidates, request.horizon = count, horizon
    made, refusals, lags, durations = 0, [], [], []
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
    return {"seconds": seconds, "candidates": count, "horizon": horizon, "calls": made,
            "answered": made - len(refusals), "failures": len(refusals), "refusals": refusals[:100],
            "call_s_median": statistics.median(durations),
            "context_age_s_max": max(lags) if lags else None,
            "context_age_s_median": statistics.median(lags) if lags else None}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--service", default=TOPICS.predict)
    parser.add_argument("--candidates", default="1,10,100")
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--return-frames", action="store_true")
    parser.add_argument("--soak", type=float, default=0.0,
                        help="instead: call back to back for this many seconds with the largest --candidates")
    parser.add_argument("--calls", type=int, default=0,
                        help="instead: this many calls back to back with the largest --candidates")
    parser.add_argument("--camera-size", default="640x512", help="WIDTHxHEIGHT of the rgb8 camera images")
    parser.add_argument("--camera-reliability", choices=sorted(POLICIES), default="best_effort",
                        help="how the camera publishes (drivers differ; sensor data profiles are best effort)")
    args = parser.parse_args(rclpy.utilities.remove_ros_args(argv if argv is not None else sys.argv)[1:])
    width, height = (int(v) for v in args.camera_size.lower().split("x"))
    # No rclpy signal handler: it would shut the context down under the threads below, leaving a call
    # waiting forever; Ctrl-C raises KeyboardInterrupt here instead, and SIGTERM ends the process.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("predictor_bench")
    camera_qos = QoSProfile(depth=5, reliability=POLICIES[args.camera_reliability])
    images = node.create_publisher(Image, TOPICS.image, camera_qos)
    poses = node.create_publisher(PoseStamped, TOPICS.pose, qos_profile_sensor_data)
    commands = node.create_publisher(PoseStamped, TOPICS.command, qos_profile_sensor_data)
    client = node.create_client(PredictActions, args.service)
    diagnostics: dict[str, str] = {}
    node.create_subscription(DiagnosticArray, TOPICS.diagnostics, lambda m: diagnostics.update(
        {kv.key: kv.value for s in m.status if "prediction service" in s.name for kv in s.values}), 10)
    executor = MultiThreadedExecutor(num_threads=2)
    executor.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.1)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()

    # Built once; only the stamps change (a 640x512 image is 1 MB to fill and copy).
    image = image_message(np.full((height, width, 3), 128, dtype=np.uint8), 0, TOPICS.camera_frame)
    pose = pose_message(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), 0, TOPICS.base_frame)

    def publish_sensors() -> None:
        """A 30 Hz camera with the measured and commanded poses, as the simulated robot publishes them."""
        tick = time.monotonic()
        while not stop.is_set():
            stamp = node.get_clock().now().nanoseconds
            set_header(image, stamp, TOPICS.camera_frame)
            set_header(pose, stamp, TOPICS.base_frame)
            images.publish(image)
            poses.publish(pose)
            commands.publish(pose)
            tick += 1 / 30
            time.sleep(max(0.0, tick - time.monotonic()))

    sensors = threading.Thread(target=publish_sensors, daemon=True)
    sensors.start()
    results = []
    try:
        if not client.wait_for_service(timeout_sec=90.0):
            print(f"no service {args.service}", file=sys.stderr)
            return 1
        time.sleep(1.0)
        counts = [int(c) for c in args.candidates.split(",")]
        if args.soak or args.calls:
            results.append(back_to_back(client, node, max(counts), args.horizon, args.soak or None,
                                        args.calls or None))
            time.sleep(1.1)  # one more /diagnostics of the predictor
            results[-1]["predictor_diagnostics"] = dict(diagnostics)
        for count in [] if args.soak or args.calls else counts:
            request = PredictActions.Request()
            request.actions = np.zeros(count * args.horizon * 5, dtype=np.float32).tolist()
            request.num_candidates, request.horizon = count, args.horizon
            request.return_frames = args.return_frames
            latencies, model, inside = [], [], []
            for repeat in range(args.repeats + 1):
                start = time.perf_counter()
                answer = client.call(request, timeout_sec=CALL_TIMEOUT_S)
                elapsed = time.perf_counter() - start
                if answer is None or not answer.success:
                    print(f"call failed: {'no answer' if answer is None else answer.message}", file=sys.stderr)
                    return 1
                if repeat:  # the first call is warm-up
                    latencies.append(elapsed)
                    model.append(answer.model_seconds)
                    inside.append(answer.total_seconds)
            latency, pure = statistics.median(latencies), statistics.median(model)
            results.append({"candidates": count, "horizon": args.horizon, "latency_s": latency,
                            "model_s": pure, "in_node_s": statistics.median(inside),
                            "overhead_fraction": (latency - pure) / pure})
    finally:
        # Both threads end before the node goes: a publish racing destroy_node aborted the process.
        stop.set()
        sensors.join()
        spinner.join()
        drain(executor)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()
    print(json.dumps({"service": args.service, "return_frames": args.return_frames, "camera_size": [width, height],
                      "camera_reliability": args.camera_reliability, "results": results}, indent=2))
    return 0
