# Bandai-Namco dataset-2, the compositional text split with a compositional validation: the same 7 held-out
# test pairs as bandai_compositional.yaml, and 7 more pairs (every take) held out of the fine-tuning as
# validation, chosen once by the same rule (each style exactly once, no content twice, none a test pair),
# so a guidance choice is made on sentences the fine-tuning never saw with motion. Unlike the test pairs,
# the validation pairs are not held out of bandai_text_pretrain.yaml's pretraining, so validation is then
# easier than test; experiment=pretrain_joint_frame_cv (bandai_text_pretrain_cv.yaml) holds them out too.
test:
  - "dataset-2_walk_elderly_*"
  - "dataset-2_walk-turn-left_feminine_*"
  - "dataset-2_run_youthful_*"
  - "dataset-2_wave-both-hands_exhausted_*"
  - "dataset-2_wave-right-hand_masculine_*"
  - "dataset-2_raise-up-left-hand_active_*"
  - "dataset-2_walk-turn-right_normal_*"
val:
  - "dataset-2_walk_active_*"
  - "dataset-2_run_elderly_*"
  - "dataset-2_walk-turn-left_normal_*"
  - "dataset-2_wave-left-hand_exhausted_*"
  - "dataset-2_raise-up-right-hand_feminine_*"
  - "dataset-2_raise-up-both-hands_masculine_*"
  - "dataset-2_wave-both-hands_youthful_*"
