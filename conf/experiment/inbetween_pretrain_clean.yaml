# inbetween_pretrain with diffusion.clean_spans = 0.5 (issue 17): half the samples keep random spans of frames
# clean at step 0, so the pretraining checkpoint in-paints zero-shot with its known frames clean, as the
# fine-tuned stage does. Otherwise the same recipe as inbetween_pretrain, whose header follows.
#
# Stage 1 of the in-betweening pipeline (issue 6): the shared backbone, pretrained at 30 fps on
# Bandai-Namco retargeted to the canonical skeleton plus the built-in corpus. The Bandai test takes
# (conf/splits/bandai.yaml) never enter training: data.holdout_test (on by default)
# keeps every source's test split out, and the val takes only feed the validation loss.
# Budget: 2,551 steps of a cosine anneal sized for 3,800: the run behind the README's in-betweening table,
# which the old 28-minute cap stopped at step 2,551 on the 2-core AMX Xeon of stop 9. Steps, not minutes,
# so every machine trains the same model (a 2-core Xeon without bf16 units takes about 2 hours);
# trainer.max_time is only a guard and run.resume=auto continues a run a session's end cut off.
defaults:
  data: bandai,builtin
  model: tiny
  trainer: cpu
  logger: default
trainer:
  max_steps: 2551
  max_time: "00:08:00:00"
  val_check_interval: 500
diffusion:
  clean_spans: 0.5
optim:
  min_lr: 1.0e-5
  total_steps: 3800
data:
  fps: 30.0
  min_frames: 16
  max_frames: 128
  sources:
    builtin:
      weight: 0.3
run:
  name: inbetween_pretrain_clean
  num_samples: 2
  resume: auto
