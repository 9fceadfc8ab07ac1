"""The ROS 2 adapter layer: the only modules that import rclpy or generated interfaces.

A node shares its robot computer with drivers and the other nodes: importing this
layer (every executable does, before PyTorch) makes OpenMP's idle threads sleep
instead of spin (``vidpred_ros.resources``).
"""

from vidpred_ros.resources import wait_passively

wait_passively()
