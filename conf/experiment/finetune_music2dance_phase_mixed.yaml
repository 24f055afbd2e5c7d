# finetune_music2dance_phase with both kinds of built-in music (data.sources.builtin.music=mixed): each dance
# carries the band or the click-and-kick track, even odds per dance, so the beat phase is learnt under both
# timbres. Measured at stop 39 (benchmarks/README.md): the first recipe whose held-out click tracks come near
# the band's as sampled, and whose beat-refined dances clear the 90% bar on every held-out set.
# Budget: 1,500 steps.
extends: finetune_music2dance_phase
data:
  sources:
    builtin:
      music: mixed
run:
  name: music2dance_phase_mixed
