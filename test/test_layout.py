"""Only the ROS adapter layer may import rclpy or ROS-generated interfaces."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "vidpred_ros"
ROS_MODULES = {"rclpy", "sensor_msgs", "geometry_msgs", "std_msgs", "std_srvs", "builtin_interfaces"}


def test_no_ros_imports_outside_the_ros_layer() -> None:
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        if "ros" in path.relative_to(PACKAGE).parts[:1]:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n.split(".")[0] in ROS_MODULES or n.startswith("vidpred_ros.srv") or
                   n.startswith("vidpred_ros.msg") for n in names):
                offenders.append(f"{path.relative_to(PACKAGE)}: {names}")
    assert not offenders
