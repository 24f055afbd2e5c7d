# The compositional text fine-tuning (text2motion_compositional) with phrased sentences: each clip's
# content and style are two phrases that the text encoder encodes one by one ("a person walks | in an
# elderly way"), so a held-out pair is two phrases each seen with motion, in a pairing never seen.
# mofusion finetune experiment=text2motion_compositional_phrased init_from=PRETRAIN_CKPT
# Budget: 1,500 steps; results in benchmarks/README.md (stop 30).
extends: text2motion_compositional
data:
  sources:
    bandai:
      sentences: phrased
run:
  name: text2motion_compositional_phrased
