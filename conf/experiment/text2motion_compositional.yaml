# Stage 3 of the text pipeline on the compositional split (conf/splits/bandai_compositional.yaml: 7 content-style pairs held out, validation take 005 of the others):
# fine-tune a pretrain_text checkpoint for text-to-motion on Bandai-Namco dataset-2 (its 10 contents x
# 7 styles), canonical skeleton, 12.5 fps, L1 on x0 with the root weight, sentences dropped with
# p = 0.1 for guidance. mofusion finetune experiment=text2motion_compositional init_from=PRETRAIN_CKPT
# Budget: 1,500 steps; wall times in benchmarks/README.md (text-to-motion).
extends: finetune_text2motion
trainer:
  max_steps: 1500
  val_check_interval: 500
data:
  sources:
    bandai:
      datasets: [2]
      split: bandai_compositional
run:
  name: text2motion_compositional
  resume: auto
