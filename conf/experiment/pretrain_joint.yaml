# Stage 1 of the joint (text + music) pipeline: one backbone with both encoders. Conditional pretraining
# on the built-in corpus (its sentences; its dance clips' synthesised beat tracks as music) and
# Bandai-Namco (content-and-style sentences), all on the canonical skeleton at 12.5 fps. Each condition
# is dropped on its own with p = 0.5 (diffusion.cond_drop); clips without one skip its encoder.
# The text benchmarks' test clips never train (conf/splits/bandai_text_pretrain.yaml), nor do the
# built-in corpus's test rounds; the music benchmark's songs are made on the fly with tempos and offsets
# outside the training draws, or are the shared real songs (benchmarks/music2dance.py).
# Bandai-Namco is drawn twice as often as the built-in corpus (weights 2 : 1), so its text sees about
# as many steps as in pretrain_text. Budget: 7,000 steps; see benchmarks/README.md (music-to-dance) for the wall time and the machine.
extends: pretrain_text
defaults:
  data: builtin,bandai
music:
  enabled: true
trainer:
  max_steps: 7000
data:
  sources:
    builtin: {}
    bandai:
      weight: 2.0  # its split, bandai_text_pretrain, comes from pretrain_text
run:
  name: joint_pretrain
