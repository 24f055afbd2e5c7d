# finetune_music2dance_wide (training tempos in bands with gaps) with the beat phase
# (finetune_music2dance_phase). In the slow band librosa's beat column runs at twice the dance's tempo, as
# it does on the held-out songs at 75-80 bpm, so the model meets a phase that it must follow every other
# beat. Budget: 1,500 steps; measured at stop 34 (benchmarks/README.md).
extends: finetune_music2dance_wide
music2dance:
  beat_phase: true
run:
  name: music2dance_wide_phase
