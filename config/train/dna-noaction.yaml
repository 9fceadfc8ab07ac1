# Ablation: DNA without the state/action input, paper preset.
model: dna-noaction
preset: paper
iterations: 100000
