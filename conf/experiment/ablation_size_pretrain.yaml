# The model size x pretraining ablation (issue 18; the paper's finding: pretraining lets a bigger model win,
# without it the bigger one overfits), on Bandai-Namco in-betweening at 30 fps on its native skeleton:
#   mofusion sweep experiment=ablation_size_pretrain [--dry-run]
# Rows: sweep.presets (SweepConfig: nano, micro, tiny) x {pretrained, scratch}. Each preset is pretrained once (inbetween_pretrain's data,
# at this file's step budget) and shared by its pretrained row, which warms up the skeleton adapter
# (pipeline.warmup_steps) then fine-tunes; the scratch row fine-tunes a random backbone with its adapter
# jointly for the same steps (init_from=scratch). Every row is scored with delta in-painting, 10 respaced
# steps (the shipped default), seed 0, on the test take 006. Budgets are steps: 2,000 pretraining steps on
# windows of at most 64 frames, 200 warm-up and 1,200 fine-tuning steps per row (on the 2-core AMX Xeon of stop 14 the CPU grid took the time benchmarks/README.md gives).
# The GPU grid: sweep.presets=[small,paper] trainer=ddp (the rows run one after another, each under the
# configured Lightning strategy).
extends: finetune_inbetween
trainer:
  max_steps: 1200
  val_check_interval: 400
optim:
  total_steps: 1200
pipeline:
  warmup_steps: 200
  lengths: [15, 30]
inbetween:
  seeds: [0]
run:
  name: ablation_size_pretrain
sweep:
  pretrain_overrides:
    - trainer.max_steps=2000
    - optim.total_steps=2000
    - optim.warmup_steps=100
    - trainer.val_check_interval=500
    - data.max_frames=64
