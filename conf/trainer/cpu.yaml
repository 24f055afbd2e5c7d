# CPU with bf16 autocast (AMX CPUs run bf16 matmuls about 8x faster than fp32)
accelerator: cpu
devices: 1
strategy: auto
precision: bf16-mixed
