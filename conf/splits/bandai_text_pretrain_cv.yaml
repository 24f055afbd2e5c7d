# The text pretraining's hold-out for an honest compositional validation: bandai_text_pretrain.yaml's clips
# (dataset-2 take 006, and the 7 compositional test pairs, every take) and the 7 validation pairs of
# bandai_compositional_cv.yaml (every take), so that the validation pairs, like the test pairs, are
# sentences no stage ever saw with motion. val: dataset-2 take 005, as in bandai_text_pretrain.yaml.
test:
  - "dataset-2_*_006"
  - "dataset-2_walk_elderly_*"
  - "dataset-2_walk-turn-left_feminine_*"
  - "dataset-2_run_youthful_*"
  - "dataset-2_wave-both-hands_exhausted_*"
  - "dataset-2_wave-right-hand_masculine_*"
  - "dataset-2_raise-up-left-hand_active_*"
  - "dataset-2_walk-turn-right_normal_*"
  - "dataset-2_walk_active_*"
  - "dataset-2_run_elderly_*"
  - "dataset-2_walk-turn-left_normal_*"
  - "dataset-2_wave-left-hand_exhausted_*"
  - "dataset-2_raise-up-right-hand_feminine_*"
  - "dataset-2_raise-up-both-hands_masculine_*"
  - "dataset-2_wave-both-hands_youthful_*"
val: ["dataset-2_*_005"]
