#!/usr/bin/env bash
# The joint (text + music) pipeline behind the music-to-dance tables and the joint model's text table of
# benchmarks/README.md, end to end and resumable:
#   1. one backbone pretrained with both encoders (conf/experiment/pretrain_joint.yaml, 7,000 steps);
#   2. music-to-dance fine-tuning from it (finetune_music2dance, 1,500 steps), and text-to-motion
#      fine-tuning on both Bandai-Namco splits (text2motion_standard / _compositional, 1,500 steps each);
#   3. benchmarks/music2dance.py (the dance rows, long songs, alternating control on the joint
#      pretraining), and the recognition protocol on both splits with the joint model's fine-tunings.
# Every training step resumes (run.resume=auto) and a finished stage is skipped (its finished.json),
# so the same command continues where a session's end cut it off.
# Usage: bash benchmarks/joint_pipeline.sh [OUT_DIR (default runs)] [extra overrides for every stage ...]
set -euo pipefail
OUT=${1:-runs}
shift || true
EXTRA=("$@")
run_stage() {  # run_stage NAME COMMAND... : skipped when OUT/NAME/finished.json exists
  local name=$1; shift
  if [[ -f "$OUT/$name/finished.json" ]]; then echo "$name: finished, skipped"; return; fi
  "$@" run.out_dir="$OUT" run.name="$name" "${EXTRA[@]}"
}
run_stage joint_pretrain mofusion pretrain experiment=pretrain_joint
PRE="$OUT/joint_pretrain/checkpoints/last.ckpt"
run_stage joint_music2dance mofusion finetune experiment=finetune_music2dance init_from="$PRE"
for split in standard compositional; do
  run_stage "joint_text2motion_$split" mofusion finetune experiment="text2motion_$split" init_from="$PRE"
done
python benchmarks/music2dance.py --ckpt "$OUT/joint_music2dance/checkpoints/last.ckpt" --mix-ckpt "$PRE" \
  --out outputs/music2dance.md
python benchmarks/text_recognition.py --split bandai \
  --ckpt "joint=$OUT/joint_text2motion_standard/checkpoints/last.ckpt" --out outputs/joint_text_recognition_bandai.md
python benchmarks/text_recognition.py --split bandai_compositional \
  --ckpt "joint=$OUT/joint_text2motion_compositional/checkpoints/last.ckpt" \
  --out outputs/joint_text_recognition_bandai_compositional.md
