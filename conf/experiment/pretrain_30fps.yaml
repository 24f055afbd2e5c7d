# The paper's extra pretraining at 30 fps before in-betweening: the same stage, continued from a
# 12.5 fps checkpoint (run.init_from=...), on windows at 30 fps.
defaults:
  data: builtin
  model: tiny
  trainer: default
  logger: default
optim:
  lr: 3.0e-4
  warmup_steps: 100
data:
  fps: 30.0
