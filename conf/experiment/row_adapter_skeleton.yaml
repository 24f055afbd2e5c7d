# Adapter table, row "skeleton adapter": rest offsets Q and group mappings M, warm-up then fine-tune,
# scored with delta in-painting. Same runs as row_post_delta.
# mofusion row experiment=row_adapter_skeleton init_from=PRETRAIN_CKPT
extends: finetune_inbetween
defaults:
  adapter: skeleton
# the tables in benchmarks/README.md were made at 20 respaced steps (the shipped default is now 10)
inbetween:
  sample_steps: 20
