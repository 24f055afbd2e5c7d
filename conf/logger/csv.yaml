csv: true
wandb: false
tensorboard: false
