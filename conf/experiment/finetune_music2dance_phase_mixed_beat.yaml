# finetune_music2dance_phase_mixed with an auxiliary beat term (music2dance.beat_loss): beat refinement's slope
# hinge (mofusion.tasks.beats.beat_hinge, joints about the root, the mean speed in the gradient) on every x0
# prediction whose song is kept, against the window's own beat column. Measured at stop 40 (benchmarks/README.md):
# as sampled it changes BAS by under 0.02 on every set and raises FID_k 1.8-2.5 times, so the shipped recipes
# leave the term at 0; versions on world speed raised BAS by making the dancer travel 2-5 times as far.
# Budget: 1,500 steps.
extends: finetune_music2dance_phase_mixed
music2dance:
  beat_loss: 1.0
run:
  name: music2dance_phase_mixed_beat
