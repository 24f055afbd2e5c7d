# Text-to-motion fine-tuning (stage finetune_text2motion): a text-pretrained backbone (pretrain with
# text.enabled=true) fine-tuned with the L1 x0 loss and a weight on the root features
# (text2motion.root_weight), sentences dropped with text2motion.cond_drop for guidance.
# Bandai-Namco's content and style labels become the sentences; the test takes never train.
# mofusion finetune experiment=finetune_text2motion init_from=PRETRAIN_CKPT
defaults:
  data: bandai
  model: tiny
  trainer: cpu
  logger: default
  adapter: none
stage: finetune_text2motion
trainer:
  max_steps: 1000
optim:
  warmup_steps: 50
data:
  max_frames: 64
run:
  name: text2motion
  num_samples: 0
