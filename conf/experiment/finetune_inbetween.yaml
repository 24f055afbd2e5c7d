# Stage 3 of the in-betweening pipeline (issue 6): fine-tune the whole model (denoiser and skeleton
# adapter) on [x0; x_t; x0] windows of Bandai-Namco's native skeleton at 30 fps: 10 context frames,
# a gap of 5-45 frames drawn per batch, one keyframe (InbetweenConfig's defaults). Needs
# init_from=WARMUP_CKPT (mofusion finetune) or a pretraining checkpoint (mofusion row runs the warm-up
# first). The Bandai test takes never enter training (data.holdout_test, on by default).
# Budget: 1,900 steps (the cosine anneal ends at the last one). On the 2-core AMX Xeon of stop 10 that
# took 21 minutes; on a 2-core AVX-512 Xeon without bf16 units expect about an hour and a quarter.
# trainer.max_time is only a guard; run.resume=auto continues a run a session's end cut off.
# lr: the paper anneals from 1e-5 for its 250M model over many GPU epochs; the tiny preset on a CPU
# budget needs 1e-3 (benchmarks/README.md: learning rate); optim.lr=1e-5 gives the paper's value.
# Only what differs from the schema's defaults is stated here.
defaults:
  data: bandai
  model: tiny
  trainer: cpu
  logger: default
  adapter: skeleton
stage: finetune_inbetween
trainer:
  max_steps: 1900
  max_time: "00:06:00:00"
  val_check_interval: 500
optim:
  min_lr: 1.0e-5
  warmup_steps: 100
  total_steps: 1900
  ema_decay: 0.995
data:
  skeleton: native
  fps: 30.0
  min_frames: 56   # context + max_gap + target_frames
  max_frames: 56
run:
  name: inbetween_skeleton
  num_samples: 0
  resume: auto
