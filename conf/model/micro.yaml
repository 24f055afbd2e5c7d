# about 1.48M parameters (with D = 204): the middle size of the CPU ablation grid (ablation_size_pretrain)
layers: 4
heads: 4
width: 144
ffn: 576
