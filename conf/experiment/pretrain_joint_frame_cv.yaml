# pretrain_joint_frame with the compositional validation pairs held out too
# (conf/splits/bandai_text_pretrain_cv.yaml): the prior for experiment=text2motion_compositional_cv, whose
# validation pairs then are, like its test pairs, sentences that no stage saw with motion.
# mofusion pretrain experiment=pretrain_joint_frame_cv run.out_dir=outputs/joint
# Budget: 7,000 steps, as pretrain_joint_frame; wall time in benchmarks/README.md (stop 33).
extends: pretrain_joint_frame
data:
  sources:
    bandai:
      split: bandai_text_pretrain_cv
run:
  name: joint_frame_pretrain_cv
