"""vidpred_ros: action-conditioned video prediction (Finn et al. 2016) for ROS 2 robots."""

from pkgutil import extend_path

from vidpred_ros.resources import wait_passively

# The generated vidpred_ros.msg/.srv may lie in another prefix than these sources: a colcon
# install beside a checkout, or the interfaces `vidpred ros build` makes for a pip install. Every
# vidpred_ros folder on sys.path is part of this package, so they import as its subpackages.
__path__ = extend_path(__path__, __name__)

# Before PyTorch loads (it reads the policy once): OpenMP's idle threads sleep instead of spinning on
# the cores a robot computer shares, in every process that imports this package first (resources.py).
wait_passively()

__version__ = "0.1.0"
