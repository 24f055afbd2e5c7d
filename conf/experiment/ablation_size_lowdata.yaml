# The size x pretraining ablation with little fine-tuning data, where the paper expects pretraining to
# matter most: the same grid as ablation_size_pretrain, fine-tuned on the first 60 Bandai-Namco clips
# (dataset-1; 58 long enough for the windows) instead of every training take, sharing that sweep's
# pretrainings (sweep.pretrain_from):
#   mofusion sweep experiment=ablation_size_lowdata sweep.pretrain_from=runs/ablation_size_pretrain
extends: ablation_size_pretrain
data:
  sources:
    bandai:
      max_clips: 60
run:
  name: ablation_size_lowdata
sweep:
  pretrain_from: runs/ablation_size_pretrain
