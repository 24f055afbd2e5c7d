# finetune_music2dance_band_window_drop (the shipped music recipe) with the beat phase
# (music2dance.beat_phase): the music encoder also gives each frame its place in the beat cycle, derived
# from librosa's beat column, through a zero-initialised projection (mofusion/nn/encoders/music.py). The
# aim is dancing on every beat at tempos outside the training draws. Budget: 1,500 steps.
extends: finetune_music2dance_band_window_drop
music2dance:
  beat_phase: true
run:
  name: music2dance_phase
