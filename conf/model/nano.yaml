# about 0.52M parameters (with D = 204): the smallest size of the CPU ablation grid (ablation_size_pretrain)
layers: 2
heads: 4
width: 112
ffn: 448
