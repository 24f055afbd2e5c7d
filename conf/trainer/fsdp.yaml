# fully sharded data parallel; every Transformer block is its own FSDP unit (auto-wrap policy)
accelerator: gpu
devices: -1
strategy: fsdp
