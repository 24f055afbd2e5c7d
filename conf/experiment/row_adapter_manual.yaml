# Adapter table, row "manual retargeting": no adapter. Fine-tune on Bandai-Namco retargeted to the
# canonical skeleton by the heuristic rules, score after inverse retargeting to the native skeleton
# (the same plans), so every row is measured on the same skeleton. No warm-up (nothing to warm up).
# mofusion row experiment=row_adapter_manual init_from=PRETRAIN_CKPT
extends: finetune_inbetween
defaults:
  adapter: none
data:
  skeleton: canonical
run:
  name: inbetween_manual
# the tables in benchmarks/README.md were made at 20 respaced steps (the shipped default is now 10)
inbetween:
  sample_steps: 20
