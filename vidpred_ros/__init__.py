"""vidpred_ros: action-conditioned video prediction (Finn et al. 2016) for ROS 2 robots."""

__version__ = "0.1.0"
