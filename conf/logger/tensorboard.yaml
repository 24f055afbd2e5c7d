csv: true
wandb: false
tensorboard: true
