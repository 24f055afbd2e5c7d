# Bandai-Namco dataset-2, the compositional text split: 7 content-style pairs held out of every stage
# (all six takes), chosen once so that each style is held out exactly once and no content twice; every
# held-out content and style still trains in its other pairs, so a test sentence was never seen with
# motion. val: take 005 of the other 63 pairs (in-distribution: it picks the guidance scale).
test:
  - "dataset-2_walk_elderly_*"
  - "dataset-2_walk-turn-left_feminine_*"
  - "dataset-2_run_youthful_*"
  - "dataset-2_wave-both-hands_exhausted_*"
  - "dataset-2_wave-right-hand_masculine_*"
  - "dataset-2_raise-up-left-hand_active_*"
  - "dataset-2_walk-turn-right_normal_*"
val: ["dataset-2_*_005"]
