# The collector's parameters for the simulated robot (the sim_robot node): its safety box (the bin's
# inside less a margin, as the planner's workspace), its push and hover heights. A real arm
# needs its own box and speed; there are no defaults.
collector:
  ros__parameters:
    workspace_low: [0.3375, -0.2125, 0.075]
    workspace_high: [0.7625, 0.2125, 0.25]
    max_speed: 0.3
    robot: sim
