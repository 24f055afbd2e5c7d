# Adapter warm-up (stage 2): the pretrained backbone frozen, the adapter alone trained with the
# unconditional diffusion loss, on one source's native skeleton. Needs init_from=PRETRAIN_CKPT.
defaults:
  data: bandai
  model: tiny
  trainer: default
  logger: default
  adapter: skeleton
stage: adapter_warmup
trainer:
  max_steps: 300
  val_check_interval: 100
optim:
  warmup_steps: 20
data:
  skeleton: native
