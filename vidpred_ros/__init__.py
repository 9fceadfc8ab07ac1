"""vidpred_ros: action-conditioned video prediction (Finn et al. 2016) for ROS 2 robots."""

from pkgutil import extend_path

# The generated vidpred_ros.msg/.srv may lie in another prefix than these sources: a colcon
# install beside a checkout, or the interfaces `vidpred ros build` makes for a pip install. Every
# vidpred_ros folder on sys.path is part of this package, so they import as its subpackages.
__path__ = extend_path(__path__, __name__)

__version__ = "0.1.0"
