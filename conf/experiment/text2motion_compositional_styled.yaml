# The compositional text fine-tuning (text2motion_compositional) with styled sentences: each styled clip
# also trains with its style alone ("a person moves in an elderly way"), half of its batches, so contrast
# guidance (benchmarks/text_recognition.py --contrast) steers away from a prediction the model learned,
# the style averaged over its contents, rather than from a sentence it never saw.
# mofusion finetune experiment=text2motion_compositional_styled init_from=PRETRAIN_CKPT
# Budget: 1,500 steps; results in benchmarks/README.md (stop 34).
extends: text2motion_compositional
data:
  sources:
    bandai:
      sentences: styled
run:
  name: text2motion_compositional_styled
