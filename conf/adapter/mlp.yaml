# The ablation baseline: one linear layer in, one out
kind: mlp
