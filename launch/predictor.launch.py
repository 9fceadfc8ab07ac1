"""ros2 launch vidpred_ros predictor.launch.py [camera:=...] [pose:=...] [commanded_pose:=...] [params:=...]"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory("vidpred_ros"))
    arguments = [
        DeclareLaunchArgument("camera", default_value="/camera/image_raw", description="sensor_msgs/Image topic"),
        DeclareLaunchArgument("pose", default_value="/gripper/pose", description="measured gripper PoseStamped"),
        DeclareLaunchArgument("commanded_pose", default_value="/gripper/commanded_pose",
                              description="commanded gripper PoseStamped"),
        DeclareLaunchArgument("params", default_value=str(share / "config" / "predictor.yaml")),
    ]
    predictor = Node(
        package="vidpred_ros", executable="predictor", name="predictor", output="screen",
        parameters=[LaunchConfiguration("params")],
        remappings=[("image", LaunchConfiguration("camera")), ("pose", LaunchConfiguration("pose")),
                    ("commanded_pose", LaunchConfiguration("commanded_pose"))],
    )
    return LaunchDescription([*arguments, predictor])
