# One CPU process. precision=auto: bf16 autocast where the CPU has AMX or AVX512-BF16 units (bf16
# matmuls several times faster than fp32), fp32 elsewhere (bf16 about 3x slower without them); every
# run prints what it resolved and why.
accelerator: cpu
devices: 1
