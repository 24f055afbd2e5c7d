# Music table, one row end to end: music-to-dance fine-tuning (finetune_music2dance, reused when
# finished), then the music-to-dance benchmark (held-out synthetic songs, and the shared real songs when
# present) at guidance 1 / 2.5, 4 samples per song, 20 respaced steps; table in <out_dir>/<name>_bench.
# mofusion row experiment=row_music2dance init_from=PRETRAIN_CKPT  (a music-trained pretraining)
extends: finetune_music2dance
pipeline:
  guidance: [1.0, 2.5]
run:
  name: row_music2dance
