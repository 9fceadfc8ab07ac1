# Parameters of `ros2 run vidpred_ros predictor` (`ros2 launch vidpred_ros predictor.launch.py` reads
# this). Only what differs from the defaults belongs here; every parameter with its default and range:
# `ros2 param describe /predictor <name>` or docs/ros.md. For example:
#   model: /path/to/checkpoint.safetensors     (or a shipped name, cdna_sv2p_small; default: cdna_small)
#   device: cuda
predictor:
  ros__parameters: {}
