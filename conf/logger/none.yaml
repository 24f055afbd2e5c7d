# no logger at all
csv: false
wandb: false
