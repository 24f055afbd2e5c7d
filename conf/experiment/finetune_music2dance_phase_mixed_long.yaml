# finetune_music2dance_phase_mixed trained six times longer. At 1,500 steps that recipe's validation loss was
# still falling fast (0.0243, 0.0181, 0.0165 at steps 500, 1,000, 1,500); at 9,000 it is 0.0069, and the
# held-out songs' dances meet the kinematic BAS bar as sampled (benchmarks/README.md, stop 46). The learning
# rate's cosine runs over the whole budget, so this is not the 1,500-step run continued.
# Budget: 9,000 steps (55 min on 2 cores in bf16-mixed, stop 46).
extends: finetune_music2dance_phase_mixed
trainer:
  max_steps: 9000
run:
  name: music2dance_phase_mixed_long
