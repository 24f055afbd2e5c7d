# finetune_music2dance_band with window standardisation of the music (music2dance.window_norm): the onset
# envelope and the MFCCs standardised over each window's own frames, so a real song's level and average
# timbre, far from any synthetic training music, no longer reach the music projection. Measured at stop 30
# (benchmarks/README.md) from the click-track joint prior, two seeds: better than finetune_music2dance_band on
# the held-out click tracks and band songs, even on the shared real songs. Budget: 1,500 steps.
extends: finetune_music2dance_band
music2dance:
  window_norm: true
run:
  name: music2dance_band_window
