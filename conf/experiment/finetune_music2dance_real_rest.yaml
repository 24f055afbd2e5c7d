# finetune_music2dance_real_segment with the encoder's beat phase unknown before a window's first tracked beat and
# after its last (music2dance.beat_phase_ends: rest) instead of carried on at the nearest period. With the phase
# carried on, the models paused on that continued clock after a crop's last tracked beat, whatever the music
# there; this recipe tests whether, beside the segments' rests, a phase that stops lets them rest too
# (benchmarks/README.md, stop 50). Every window's edges get the unknown phase as well, up to a beat.
# Budget: 9,000 steps, as finetune_music2dance_real (wall time in benchmarks/README.md).
extends: finetune_music2dance_real_segment
music2dance:
  beat_phase_ends: rest
run:
  name: music2dance_real_rest
