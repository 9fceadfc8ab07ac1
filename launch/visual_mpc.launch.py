"""ros2 launch vidpred_ros visual_mpc.launch.py [seed:=0] [objects:=novel] [params:=...]

Visual MPC without hardware: the simulated robot publishes the camera, the gripper poses and a
pixel goal; the predictor imagines and scores candidate actions; the planner runs CEM through the
predictor's service and sends target poses back to the robot. All three use the package's topic
names (vidpred_ros.topics.Topics), so nothing needs remapping.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory("vidpred_ros"))
    params = LaunchConfiguration("params")
    arguments = [
        DeclareLaunchArgument("seed", default_value="0", description="first scene seed of the simulated robot"),
        DeclareLaunchArgument("objects", default_value="novel", description="seen or novel objects"),
        DeclareLaunchArgument("params", default_value=str(share / "config" / "visual_mpc.yaml"),
                              description="parameters of the three nodes"),
    ]
    robot = Node(package="vidpred_ros", executable="sim_robot", name="sim_robot", output="screen",
                 parameters=[params, {"seed": LaunchConfiguration("seed"), "objects": LaunchConfiguration("objects")}])
    predictor = Node(package="vidpred_ros", executable="predictor", name="predictor", output="screen",
                     parameters=[params])
    planner = Node(package="vidpred_ros", executable="planner", name="planner", output="screen",
                   parameters=[params])
    return LaunchDescription([*arguments, robot, predictor, planner])
