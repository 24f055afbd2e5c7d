# finetune_music2dance_wide (training tempos in bands with gaps) with the beat phase
# (finetune_music2dance_phase). Since stop 38 the built-in songs' beat column starts at their known tempo
# and has its phase checked on the low band (mofusion.formats.music), so it is right in every band and the
# model learns to follow it at slow and fast tempos; before, librosa ran at twice the dance's tempo in the
# slow band. Budget: 1,500 steps; measured at stops 34 and 38 (benchmarks/README.md).
extends: finetune_music2dance_wide
music2dance:
  beat_phase: true
run:
  name: music2dance_wide_phase
