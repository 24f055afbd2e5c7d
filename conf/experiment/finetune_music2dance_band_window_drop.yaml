# finetune_music2dance_band_window with feature-group dropout (music2dance.group_drop): each training window's
# onset envelope, MFCCs, chroma and peaks are blanked independently with probability 0.25 (the beat column
# never), so the model learns to dance from librosa's beats too, the one signal of the same kind on the
# synthetic band and on real songs. Measured at stop 31 (benchmarks/README.md). Budget: 1,500 steps.
extends: finetune_music2dance_band_window
music2dance:
  group_drop: 0.25
run:
  name: music2dance_band_window_drop
