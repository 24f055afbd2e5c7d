# text2motion_compositional with a compositional validation (conf/splits/bandai_compositional_cv.yaml: the
# same 7 test pairs, and 7 more pairs held out of the fine-tuning for choosing the guidance).
# mofusion finetune experiment=text2motion_compositional_cv init_from=PRETRAIN_CKPT
# With PRETRAIN_CKPT from experiment=pretrain_joint_frame_cv, no stage sees the validation pairs either.
extends: text2motion_compositional
data:
  sources:
    bandai:
      split: bandai_compositional_cv
run:
  name: text2motion_compositional_cv
