# finetune_music2dance_band_window_drop with training tempos in three bands, 55-70, 90-140 and 170-200 bpm,
# drawn uniformly over their union (data.sources.builtin.dance_tempo=uniform, tempo_bands), in place of six
# fixed tempos in 90-140. The benchmark's held-out tempos (75, 80, 150, 160 bpm) and validation tempos (85,
# 145) fall in the gaps, so they stay outside the training draws; benchmarks/music2dance.py checks that
# against the checkpoint's own draws.
# Measured at stop 32 (benchmarks/README.md), two seeds: better than the grid on the held-out band songs, worse
# on the shared real songs, so finetune_music2dance_band_window_drop stays the shipped recipe. Budget: 1,500 steps.
extends: finetune_music2dance_band_window_drop
data:
  sources:
    builtin:
      dance_tempo: uniform
      tempo_bands: [[55, 70], [90, 140], [170, 200]]
run:
  name: music2dance_wide
