"""The ROS 2 adapter layer: the only modules that import rclpy or generated interfaces."""
