# CSV always, wandb offline (set WANDB_MODE=online or logger.wandb_mode=online to sync)
