"""ros2 launch vidpred_ros predictor.launch.py [camera:=...] [pose:=...] [commanded_pose:=...] [params:=...]

The topic defaults are the package's own (vidpred_ros.topics.Topics), the ones `ros2 run` uses.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription
from vidpred_ros.topics import Topics

TOPICS = Topics()
#: launch argument -> (the node's topic, what it carries)
REMAPPABLE = {
    "camera": (TOPICS.image, "sensor_msgs/Image topic"),
    "pose": (TOPICS.pose, "measured gripper PoseStamped"),
    "commanded_pose": (TOPICS.command, "commanded gripper PoseStamped"),
}


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory("vidpred_ros"))
    arguments = [DeclareLaunchArgument(name, default_value=topic, description=text)
                 for name, (topic, text) in REMAPPABLE.items()]
    arguments.append(DeclareLaunchArgument("params", default_value=str(share / "config" / "predictor.yaml")))
    predictor = Node(
        package="vidpred_ros", executable="predictor", name="predictor", output="screen",
        parameters=[LaunchConfiguration("params")],
        remappings=[(topic, LaunchConfiguration(name)) for name, (topic, _) in REMAPPABLE.items()],
    )
    return LaunchDescription([*arguments, predictor])
