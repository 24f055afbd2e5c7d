# data-parallel over every GPU of the node; multi-node: trainer.num_nodes=N under torchrun or SLURM
accelerator: gpu
devices: -1
strategy: ddp
