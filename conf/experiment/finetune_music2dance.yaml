# Music-to-dance fine-tuning (stage finetune_music2dance): a music-pretrained backbone (pretrain with
# music.enabled=true, e.g. pretrain_joint) fine-tuned on dances with their music, L1 on x0 with the root
# weight (music2dance.root_weight), the music dropped with p = 0.1 (music2dance.cond_drop) for guidance.
# Data: the built-in corpus's dances alone (tempos 90-140 bpm, first beat 0.2-0.6 s: the training
# draws), canonical skeleton, 12.5 fps, windows of 4-8 s. AIST++ users: data=aistpp.
# mofusion finetune experiment=finetune_music2dance init_from=PRETRAIN_CKPT
# The backbone gains the frame-aligned music path (music2dance.frame_cond, zero-initialised: frame k's
# music token added to motion token k): through cross-attention alone the model danced at one tempo
# whatever the song (benchmarks/README.md, music results).
# Budget: 1,500 steps; wall time in benchmarks/README.md (music-to-dance).
defaults:
  data: builtin
  model: tiny
  trainer: cpu
  logger: default
  adapter: none
stage: finetune_music2dance
trainer:
  max_steps: 1500
  val_check_interval: 500
optim:
  warmup_steps: 50
music2dance:
  frame_cond: true
data:
  min_frames: 50
  max_frames: 100
  sources:
    builtin:
      kinds: [dance]
      num_clips: 400
run:
  name: music2dance
  num_samples: 0
  resume: auto
