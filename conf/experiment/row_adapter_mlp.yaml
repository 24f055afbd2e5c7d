# Adapter table, row "MLP": one linear layer in and one out instead of the skeleton adapter; the same
# warm-up, fine-tuning budget and delta in-painting.
# mofusion row experiment=row_adapter_mlp init_from=PRETRAIN_CKPT
extends: finetune_inbetween
defaults:
  adapter: mlp
run:
  name: inbetween_mlp
# the tables in benchmarks/README.md were made at 20 respaced steps (the shipped default is now 10)
inbetween:
  sample_steps: 20
