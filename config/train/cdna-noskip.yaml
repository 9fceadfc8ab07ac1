# Ablation: CDNA without skip connections (closest to Shi et al.'s ConvLSTM), paper preset.
model: cdna-noskip
preset: paper
iterations: 100000
