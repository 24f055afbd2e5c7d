# Stage 3 of the in-betweening pipeline (issue 6): fine-tune the whole model (denoiser and skeleton
# adapter) on [x0; x_t; x0] windows of Bandai-Namco's native skeleton at 30 fps: 10 context frames,
# a gap of 5-45 frames drawn per batch, one keyframe. Needs init_from=WARMUP_CKPT (mofusion finetune)
# or a pretraining checkpoint (mofusion row runs the warm-up first). The Bandai test takes never
# enter training (data.holdout_test). Budget: 25 minutes on 2 CPU cores (1,900 steps took 21 minutes,
# so the cosine anneal ends inside the budget; trainer.max_time is the guard).
# lr: the paper anneals from 1e-5 for its 250M model over many GPU epochs; the tiny preset on a
# 25-minute CPU budget needs 1e-3 (at 1e-4 the validation loss after 3,500 steps was 0.318; at 1e-3
# it was 0.225 by step 1,000; optim.lr=1e-5 gives the paper's value).
defaults:
  data: bandai
  model: tiny
  trainer: cpu
  logger: default
  adapter: skeleton
stage: finetune_inbetween
trainer:
  max_steps: 1900
  max_time: "00:00:25:00"
  val_check_interval: 500
optim:
  lr: 1.0e-3
  min_lr: 1.0e-5
  warmup_steps: 100
  total_steps: 1900
  ema_decay: 0.995
data:
  skeleton: native
  fps: 30.0
  min_frames: 56   # context + max_gap + target_frames
  max_frames: 56
  batch_size: 32
  holdout_test: true
inbetween:
  context: 10
  min_gap: 5
  max_gap: 45
  target_frames: 1
  l1: 1.0
  fk: 1.0
  foot: 1.0
  postprocessor: delta
  sample_steps: 20
  repaint_jump: 5
  repaint_repeats: 2
  bf16_sampling: true
  seeds: [0, 1, 2]
pipeline:
  warmup_steps: 300
  warmup_lr: 1.0e-3
  warmup_max_time: "00:00:03:00"
  postprocessors: [delta]
  lengths: [5, 15, 30]
run:
  name: inbetween_skeleton
  num_samples: 0
