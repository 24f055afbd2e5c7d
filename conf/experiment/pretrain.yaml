# Pretraining (stage 1): the x0 DDPM on the mixed corpus at 12.5 fps, condition dropout 0.5.
# Defaults are the README's main job: the built-in corpus, the tiny preset, CPU-sized.
defaults:
  data: builtin
  model: tiny
  trainer: default
  logger: default
trainer:
  max_steps: 600        # about 3 minutes on 2 CPU cores with the tiny preset
  val_check_interval: 200
optim:
  warmup_steps: 50
