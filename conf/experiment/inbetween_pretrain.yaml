# Stage 1 of the in-betweening pipeline (issue 6): the shared backbone, pretrained at 30 fps on
# Bandai-Namco retargeted to the canonical skeleton plus the built-in corpus. The Bandai test takes
# (conf/splits/bandai.yaml) never enter training: data.holdout_test (on by default, set here explicitly)
# keeps every source's test split out, and the val takes only feed the validation loss.
# Budget: 28 minutes on 2 CPU cores (trainer.max_time), the anneal sized for that.
defaults:
  data: bandai,builtin
  model: tiny
  trainer: cpu
  logger: default
stage: pretrain
trainer:
  max_steps: 3800
  max_time: "00:00:28:00"
  val_check_interval: 500
optim:
  lr: 1.0e-3
  min_lr: 1.0e-5
  warmup_steps: 200
  total_steps: 3800
data:
  fps: 30.0
  batch_size: 32
  min_frames: 16
  max_frames: 128
  holdout_test: true
  exclude: ["kit:@val", "kit:@test"]
  sources:
    builtin:
      weight: 0.3
run:
  name: inbetween_pretrain
  num_samples: 2
