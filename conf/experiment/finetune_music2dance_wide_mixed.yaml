# finetune_music2dance_wide with both kinds of built-in music: each dance carries the band or the
# click-and-kick track, even odds per dance (data.sources.builtin.music=mixed), so every tempo is heard in both
# timbres.
# Measured at stop 32 (benchmarks/README.md): the best so far on the held-out click tracks, the worst of the
# three on the shared real songs. Budget: 1,500 steps.
extends: finetune_music2dance_wide
data:
  sources:
    builtin:
      music: mixed
run:
  name: music2dance_wide_mixed
