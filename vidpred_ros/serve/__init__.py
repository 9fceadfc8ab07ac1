"""The predictor core the ROS node calls: context buffer, request validation, batched rollout."""
