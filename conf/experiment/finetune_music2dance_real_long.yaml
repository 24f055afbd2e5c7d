# finetune_music2dance_real trained twice as long, 18,000 steps, so that the built-in dances, which get half the
# batches, see as many as in finetune_music2dance_phase_mixed_long's 9,000 (benchmarks/README.md, stop 48).
# Same prior, sources and learning-rate schedule (the cosine anneal ends at the last step).
# Budget: 18,000 steps (wall time in benchmarks/README.md, stop 48).
extends: finetune_music2dance_real
trainer:
  max_steps: 18000
run:
  name: music2dance_real_long
