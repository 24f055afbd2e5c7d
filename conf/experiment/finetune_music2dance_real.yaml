# finetune_music2dance_phase_mixed_long with real recordings beside the synthetic ones: the built-in corpus's
# 400 dances (band or click tracks) and, drawn as often, segments of 27 free game-music tracks
# (benchmarks/training_music.sh), each danced by the built-in dancer on librosa's beats of the song
# (mofusion/data/sources/music_folder.py). Segments whose tracked tempo lies outside the built-in dances'
# 90-140 bpm are skipped (249 segments of 17 songs remain), so the held-out tempos stay held out. Until now no training
# clip had a real recording; the real test songs' dances stayed far below the synthetic ones'
# (benchmarks/README.md, stop 46). None of the training songs is a validation or test song.
# Budget: 9,000 steps (wall time in benchmarks/README.md, stop 47).
extends: finetune_music2dance_phase_mixed_long
defaults:
  data: builtin,music_folder
data:
  sources:
    music_folder:
      root: outputs/training_music
run:
  name: music2dance_real
