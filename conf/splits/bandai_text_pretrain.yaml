# The text pretraining's hold-out: the union of the two text benchmark splits' test clips
# (conf/splits/bandai.yaml: dataset-2 take 006; conf/splits/bandai_compositional.yaml: 7 content-style
# pairs, every take), so one pretraining serves the fine-tuning of both. val: dataset-2 take 005.
test:
  - "dataset-2_*_006"
  - "dataset-2_walk_elderly_*"
  - "dataset-2_walk-turn-left_feminine_*"
  - "dataset-2_run_youthful_*"
  - "dataset-2_wave-both-hands_exhausted_*"
  - "dataset-2_wave-right-hand_masculine_*"
  - "dataset-2_raise-up-left-hand_active_*"
  - "dataset-2_walk-turn-right_normal_*"
val: ["dataset-2_*_005"]
