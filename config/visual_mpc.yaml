# Parameters of `ros2 launch vidpred_ros visual_mpc.launch.py`: simulated robot, predictor, planner.
sim_robot:
  ros__parameters:
    num_objects: 3
predictor:
  ros__parameters:
    # model: defaults to the shipped share/vidpred_ros/models/cdna_small.safetensors
    device: cpu
    chunk_size: 64             # on 2 CPU cores ~25 % faster than 256; raise it on a GPU
    context_max_age: 1.0       # s
    sync_tolerance: 0.045      # s: the simulated robot's 10 Hz timer jitters on a busy CPU
planner:
  ros__parameters:
    samples: 100               # CEM samples per iteration (visual foresight: 200-800 on a GPU)
    iterations: 3
    elites: 10
    distinct_actions: 4
    action_repeat: 2           # horizon 8 steps = 0.8 s
    execute_steps: 2
    max_step: 0.015            # m per 10 Hz step, the recorded pushes' speed
    # The simulated bin's inside less a margin (vidpred_ros.sim.task.WORKSPACE_LOW/HIGH).
    workspace_low: [0.3375, -0.2125]
    workspace_high: [0.7625, 0.2125]
