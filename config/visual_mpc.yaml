# Parameters of `ros2 launch vidpred_ros visual_mpc.launch.py`: simulated robot, predictor, planner.
# Only what differs from the defaults belongs here (`ros2 param describe <node> <name>`, docs/ros.md).
predictor:
  ros__parameters:
    sync_tolerance: 0.045      # s: the simulated robot's 10 Hz timer jitters on a busy CPU
planner:
  ros__parameters:
    # The simulated bin's inside less a margin (vidpred_ros.sim.task.WORKSPACE_LOW/HIGH).
    workspace_low: [0.3375, -0.2125]
    workspace_high: [0.7625, 0.2125]
