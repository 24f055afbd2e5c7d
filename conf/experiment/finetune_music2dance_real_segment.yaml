# finetune_music2dance_real with each real segment its own recording, as the music benchmark crops a test song:
# the model hears the segment's features alone, their beat column tracked on it, and the dancer dances on those
# beats and rests, upright, outside them (music_folder's beats: segment). Under the song's beats the column never
# stops inside a window, so the models went on pausing on the beat where a test crop's tracker had trimmed its
# weak end beats or a song's last note decayed (benchmarks/README.md, stops 49 and 50).
# Budget: 9,000 steps, as finetune_music2dance_real (wall time in benchmarks/README.md, stop 50).
extends: finetune_music2dance_real
data:
  sources:
    music_folder:
      beats: segment
run:
  name: music2dance_real_segment
