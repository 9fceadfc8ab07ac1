# The paper's diff on the paper preset with the original training defaults (docs/paper.md).
model: diff
preset: paper
iterations: 100000
batch_size: 32
lr: 0.001
sequence_length: 10
context_frames: 2
schedule_k: 900
state_loss_weight: 0.0001
val_every: 1000
checkpoint_every: 1000
