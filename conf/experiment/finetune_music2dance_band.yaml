# finetune_music2dance on the built-in dances with the randomised band (procedural.synth_band) as their
# music in place of the click-and-kick track. init_from a music-trained pretraining: pretrain_joint_frame
# (click tracks; the music encoder keeps its statistics) or pretrain_joint_frame_band (the band). Both were
# measured at stop 29 (benchmarks/README.md). Budget: 1,500 steps.
extends: finetune_music2dance
data:
  sources:
    builtin:
      music: band
run:
  name: music2dance_band
