"""ros2 launch vidpred_ros predictor.launch.py [robot:=sim|tf_arm|joint_arm|FILE.yaml] [params:=...]

The robot mapping names the camera, state and action streams the predictor subscribes to (the
same file the converter read when the model's training data was made).
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory("vidpred_ros"))
    arguments = [
        DeclareLaunchArgument("robot", default_value="sim",
                              description="robot mapping: a shipped name or a YAML file"),
        DeclareLaunchArgument("params", default_value=str(share / "config" / "predictor.yaml"),
                              description="the predictor's parameter file (every parameter: docs/ros.md)"),
    ]
    predictor = Node(package="vidpred_ros", executable="predictor", name="predictor", output="screen",
                     parameters=[LaunchConfiguration("params"), {"robot": LaunchConfiguration("robot")}])
    return LaunchDescription([*arguments, predictor])
