# The shipped default model's settings: small CDNA on simulated seen-object pushes, 1,200 iterations
# (under an hour on a 2-core CPU; `vidpred claims` trains each model this far). The shipped model
# itself was trained on to 2,400 with `--resume iterations=2400` (docs/shipped-model.md). Departs
# from the paper's defaults only where the CPU budget forces it: 1,200 iterations instead of 100k,
# so scheduled sampling uses k = 90 (ground truth fades out by ~800 iterations, as k = 900 does by
# ~9,850 in the paper's run).
model: cdna
preset: small
iterations: 1200
batch_size: 32
lr: 0.001
sequence_length: 10
context_frames: 2
schedule_k: 90
state_loss_weight: 0.0001
val_every: 100
val_batches: 4
checkpoint_every: 100
log_every: 10
image_every: 500
in_memory: true
threads: 2
