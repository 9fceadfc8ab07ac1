# Parameters of `ros2 run vidpred_ros predictor` (ros2 launch vidpred_ros predictor.launch.py reads this).
predictor:
  ros__parameters:
    # model: defaults to the shipped share/vidpred_ros/models/cdna_small.safetensors
    device: cpu
    max_candidate_steps: 20000   # largest num_candidates x horizon per request
    chunk_size: 256              # candidates imagined at once
    context_max_age: 1.0         # s
    sync_tolerance: 0.03         # s
    frame_id: camera_optical_frame
