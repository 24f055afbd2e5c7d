# fully sharded data parallel; every Transformer block is its own FSDP unit (auto-wrap policy)
accelerator: gpu
devices: -1
strategy: fsdp
precision: auto  # bf16-mixed on GPUs with bf16, else 32-true
