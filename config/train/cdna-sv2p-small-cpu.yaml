# The stochastic counterpart of cdna-small-cpu: small CDNA with an SV2P latent (docs/paper.md),
# trained alike, with SV2P's three phases scaled to 1,200 iterations as the scheduled sampling is:
# 300 with the latent from the prior, 300 from the inference network without the KL term, then the
# KL weight rising over 300 to SV2P's 1e-3 (the paper: 25k, 25k, and to 100k of 100k+).
# It can start from a trained deterministic checkpoint (init=CKPT latent_prior_steps=0; docs/paper.md).
model: cdna-sv2p
preset: small
iterations: 1200
batch_size: 32
lr: 0.001
sequence_length: 10
context_frames: 2
schedule_k: 90
state_loss_weight: 0.0001
latent_prior_steps: 300
latent_posterior_steps: 300
kl_anneal_steps: 300
kl_weight: 0.001
val_every: 100
val_batches: 4
checkpoint_every: 100
log_every: 10
image_every: 500
in_memory: true
threads: 2
