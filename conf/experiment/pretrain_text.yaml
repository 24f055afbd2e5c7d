# Stage 1 of the text pipeline: conditional pretraining on Bandai-Namco (both datasets) retargeted to
# the canonical skeleton at 12.5 fps, every clip with its content-and-style sentence through the frozen
# offline MiniLM, dropped with p = 0.5 (diffusion.cond_drop). The test clips of both text benchmark
# splits never train (conf/splits/bandai_text_pretrain.yaml: take 006 and the 7 held-out pairs), so one
# pretraining serves both fine-tunings. Windows of 16-64 frames (1.3-5.1 s).
# Budget: 6,000 steps; see benchmarks/README.md (text-to-motion) for the wall time and the machine.
# run.resume=auto continues a run a session's end cut off.
defaults:
  data: bandai
  model: tiny
  trainer: cpu
  logger: default
trainer:
  max_steps: 6000
  val_check_interval: 500
optim:
  warmup_steps: 50
text:
  enabled: true
data:
  min_frames: 16
  max_frames: 64
  sources:
    bandai:
      split: bandai_text_pretrain
run:
  name: text_pretrain
  num_samples: 0
  resume: auto
