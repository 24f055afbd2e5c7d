#!/usr/bin/env bash
# The text pipeline behind the text tables of benchmarks/README.md, end to end and resumable:
#   1. conditional pretraining (conf/experiment/pretrain_text.yaml, 6,000 steps);
#   2. text-to-motion fine-tuning on each Bandai-Namco dataset-2 split (text2motion_standard,
#      text2motion_compositional; 1,500 steps each);
#   3. the recognition protocol on both splits and the TEMOS protocol on the standard one.
# Every training step resumes (run.resume=auto) and a finished stage is skipped (its finished.json),
# so the same command continues where a session's end cut it off.
# Usage: bash benchmarks/text_pipeline.sh [OUT_DIR (default runs)] [extra overrides for every stage ...]
set -euo pipefail
OUT=${1:-runs}
shift || true
run_stage() {  # run_stage NAME COMMAND... : skipped when OUT/NAME/finished.json exists
  local name=$1; shift
  if [[ -f "$OUT/$name/finished.json" ]]; then echo "$name: finished, skipped"; return; fi
  "$@" run.out_dir="$OUT" "${EXTRA[@]}"
}
EXTRA=("$@")
run_stage text_pretrain mofusion pretrain experiment=pretrain_text
PRE="$OUT/text_pretrain/checkpoints/last.ckpt"
for split in standard compositional; do
  run_stage "text2motion_$split" mofusion finetune experiment="text2motion_$split" init_from="$PRE"
done
python benchmarks/text_recognition.py --split bandai \
  --ckpt "t2m=$OUT/text2motion_standard/checkpoints/last.ckpt" --out outputs/text_recognition_bandai.md
python benchmarks/text_recognition.py --split bandai_compositional \
  --ckpt "t2m=$OUT/text2motion_compositional/checkpoints/last.ckpt" --out outputs/text_recognition_bandai_compositional.md
python benchmarks/text2motion.py --ckpt "t2m=$OUT/text2motion_standard/checkpoints/last.ckpt" --guidance 1,2.5,5 \
  --out outputs/text2motion.md
