# What to push where, in camera pixels: a tracker or a user interface publishes it, the planner
# follows it. (u, v) = (column, row) of the camera image, row-major (D, 2) with D >= 1 pairs.
std_msgs/Header header
float32[] designated_pixels   # where the things to move are now
float32[] goal_pixels         # where each should end up
