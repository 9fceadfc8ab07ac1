"""The live robot interface, shared by the converters and the node: the robot mapping, pose vectors,
message conversions, streams resampled at grid times, and the preprocessing the model sees."""
