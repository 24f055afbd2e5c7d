# Text table, one row end to end: text-to-motion fine-tuning on the standard split (text2motion_standard,
# reused when finished), then the recognition benchmark there at guidance 1 / 2.5 / 5 (the scale chosen
# on validation marked), 10 samples per test clip, 20 respaced steps; table in <out_dir>/<name>_bench.
# mofusion row experiment=row_text2motion init_from=PRETRAIN_CKPT  (a text-trained pretraining)
# For the compositional split: data.bandai.split=bandai_compositional data.bandai.datasets=[2].
extends: text2motion_standard
run:
  name: row_text2motion
