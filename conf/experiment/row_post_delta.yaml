# Post-processor table, row "delta": the skeleton-adapter pipeline (shared fine-tuned run
# inbetween_skeleton, reused when finished), scored with delta in-painting, 20 respaced steps (inbetween.sample_steps), seeds 0-2.
# mofusion row experiment=row_post_delta init_from=PRETRAIN_CKPT
extends: finetune_inbetween
# the tables in benchmarks/README.md were made at 20 respaced steps (the shipped default is now 10)
inbetween:
  sample_steps: 20
