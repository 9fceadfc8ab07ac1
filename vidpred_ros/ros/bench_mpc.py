"""`ros2 run vidpred_ros bench_mpc`: the visual MPC graph on this machine, as JSON.

Starts the simulated robot, the predictor and the planner (as processes with
the launch file's parameters, or through ``ros2 launch`` with ``--launch``),
optionally beside busy processes (``--hogs``), and watches them: plans made,
the object's distance to its goal, the predictor's received camera rate and
how long its calls took. Before the graph starts, the planner's request shape
is timed in this quiet process with the predictor's defaults, (and again
after it, a shared machine's speed drifts), so the report says how much the
graph slows a request. It stops at ``--seconds``, or as soon
as ``--until-plans`` plans have run and the object is ``--until-closer`` of
its distance closer.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64

from vidpred_ros import assets
from vidpred_ros.cpu_load import CPUHogs
from vidpred_ros.plan.mpc import PlannerOptions
from vidpred_ros.ros.processes import ROS2, interrupt, node_command, start
from vidpred_ros.ros.runner import Spinner
from vidpred_ros.topics import Topics
from vidpred_ros.typed_json import to_text

TOPICS = Topics()
NODES = ("sim_robot", "predictor", "planner")


class GraphWatch:
    """What the visual MPC graph says about itself: distances, both nodes' /diagnostics, targets sent."""

    def __init__(self, node) -> None:
        self.lock = threading.Lock()
        self.distances: list[float] = []
        self.by_plan: list[float] = []  # the distance when each plan had been made
        self.targets = 0
        self.planner: dict[str, str] = {}
        self.predictor: list[dict[str, str]] = []
        self.call_seconds: list[float] = []  # the predictor's model seconds of each call answered
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(Float64, "/sim_robot/distance_to_goal", self.on_distance, reliable)
        node.create_subscription(PoseStamped, TOPICS.target, self.on_target, reliable)
        node.create_subscription(DiagnosticArray, TOPICS.diagnostics, self.on_diagnostics, 10)

    def on_distance(self, msg: Float64) -> None:
        with self.lock:
            self.distances.append(float(msg.data))

    def on_target(self, _msg) -> None:
        with self.lock:
            self.targets += 1

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            with self.lock:
                if status.name.endswith("visual MPC"):
                    if int(values.get("plans", 0)) > int(self.planner.get("plans", 0)) and self.distances:
                        self.by_plan.append(round(self.distances[-1], 4))
                    self.planner = values
                elif status.name.endswith("prediction service"):
                    answered = [int(s.get("calls answered", 0)) for s in self.predictor[-1:]]
                    if answered and int(values.get("calls answered", 0)) > answered[0]:
                        self.call_seconds.append(float(values["last call model s"]))
                    self.predictor.append(values)

    def plans(self) -> int:
        with self.lock:
            return int(self.planner.get("plans", 0))

    def closer(self) -> float:
        """How much of its first distance to the goal the object has come closer (0 until it is known)."""
        with self.lock:
            return 1.0 - self.distances[-1] / self.distances[0] if self.distances and self.distances[0] else 0.0

    def report(self) -> dict:
        with self.lock:
            rates = [float(v["camera received Hz"]) for v in self.predictor if "camera received Hz" in v]
            first = next((i for i, rate in enumerate(rates) if rate > 0), len(rates))
            rates = rates[first:]  # from the camera's first frames on
            answered = [v for v in self.predictor if v.get("context") == "ok"]
            return {"plans": int(self.planner.get("plans", 0)), "targets_sent": self.targets,
                    "distance_start_m": self.distances[0] if self.distances else None,
                    "distance_end_m": self.distances[-1] if self.distances else None,
                    "distance_min_m": min(self.distances) if self.distances else None,
                    "distance_after_each_plan_m": list(self.by_plan),
                    "planner": dict(self.planner),
                    "predictor_calls_model_s": self.call_seconds,
                    "predictor_call_model_s_median": statistics.median(self.call_seconds) if self.call_seconds
                    else None,
                    "camera_received_hz_min": min(rates[2:], default=None),  # the rate's 2 s window full
                    "camera_received_hz_median": statistics.median(rates) if rates else None,
                    "seconds_with_a_context": len(answered), "seconds_watched": len(self.predictor),
                    "predictor": self.predictor[-1] if self.predictor else {}}


def quiet_request_seconds(params: dict, repeats: int = 3) -> float:
    """The planner's request (samples x horizon, one designated pixel) in this process, with the predictor's
    parameters from ``params``: the reference a loaded graph is compared with."""
    from vidpred_ros.bench.plan import planning_scene
    from vidpred_ros.model.checkpoint import load_model
    from vidpred_ros.serve.core import PredictorCore, PredictRequest, ServeOptions

    serve = ServeOptions(**{k: v for k, v in params.get("predictor", {}).get("ros__parameters", {}).items()
                            if k in ServeOptions.__dataclass_fields__})
    plan = PlannerOptions(**{k: v for k, v in params.get("planner", {}).get("ros__parameters", {}).items()
                             if k in PlannerOptions.__dataclass_fields__})
    core = PredictorCore(load_model(assets.model_path(serve.model)), serve)
    core.warm_up()
    scene = planning_scene(core)
    actions = np.tile(scene.commanded.astype(np.float32), plan.samples * plan.horizon)
    request = PredictRequest(actions, plan.samples, plan.horizon, return_frames=False, goal=scene.goal)
    core.predict(scene.context, request)
    return statistics.median(core.predict(scene.context, request).model_seconds for _ in range(repeats))


def graph_commands(params: Path, seed: int = 0, launch: bool = False) -> list[list[str]]:
    """The visual MPC graph as `ros2 launch` starts it, or as the processes the launch file starts."""
    if launch:
        return [[ROS2, "launch", "vidpred_ros", "visual_mpc.launch.py", f"params:={params}", f"seed:={seed}"]]
    return [[*node_command(name), "--ros-args", "--params-file", str(params),
             *(["-p", f"seed:={seed}"] if name == "sim_robot" else [])] for name in NODES]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--params", type=Path, default=assets.CONFIG / "visual_mpc.yaml",
                        help="the three nodes' parameters")
    parser.add_argument("--seconds", type=float, default=240.0, help="longest watch")
    parser.add_argument("--until-plans", type=int, default=0, help="stop once this many plans ran ...")
    parser.add_argument("--until-closer", type=float, default=1.0,
                        help="... and the object came this fraction of its distance closer to its goal")
    parser.add_argument("--hogs", type=int, default=0, help="busy processes beside the graph")
    parser.add_argument("--seed", type=int, default=0, help="the simulated robot's first scene seed")
    parser.add_argument("--launch", action="store_true", help="start the graph with `ros2 launch`")
    parser.add_argument("--no-reference", action="store_true", help="skip timing the request in a quiet process")
    args = parser.parse_args(rclpy.utilities.remove_ros_args(argv if argv is not None else sys.argv)[1:])
    if args.launch and ROS2 is None:
        parser.error("--launch needs the ros2 command (not on pip)")
    params = yaml.safe_load(args.params.read_text())
    before = None if args.no_reference else quiet_request_seconds(params)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("visual_mpc_bench")
    watch = GraphWatch(node)
    spinner = Spinner(node)
    hogs = CPUHogs(args.hogs)
    commands = graph_commands(args.params, args.seed, args.launch)
    processes, start_time = [], time.monotonic()
    try:
        if args.hogs:
            hogs.start()
        processes = [start(command, output=sys.stderr) for command in commands]
        while time.monotonic() - start_time < args.seconds and all(p.poll() is None for p in processes):
            if args.until_plans and watch.plans() >= args.until_plans and watch.closer() >= args.until_closer:
                break
            time.sleep(0.5)
        elapsed = time.monotonic() - start_time
    finally:
        for process in processes:
            interrupt(process)
        codes = [process.wait(timeout=60) for process in processes]
        hogs.stop()
        spinner.stop()
        node.destroy_node()
        rclpy.shutdown()
    # The quiet reference once more after the graph: a shared machine's own speed drifts meanwhile.
    after = None if args.no_reference else quiet_request_seconds(params)
    reference = None if before is None else (before + after) / 2
    report = watch.report()
    closest = 1.0 - report["distance_min_m"] / report["distance_start_m"] if report["distance_start_m"] else None
    call = report["predictor_call_model_s_median"]
    print(to_text({"started_by": "ros2 launch" if args.launch else "processes", "hogs": args.hogs,
                      "seed": args.seed, "seconds": round(elapsed, 1), "exit_codes": codes,
                      "closest_fraction": closest, "quiet_request_s": [before, after],
                      "loaded_over_quiet": call / reference if call and reference else None, **report}))
    return 0 if all(code == 0 for code in codes) else 1
