#!/usr/bin/env bash
# The joint (text + music) pipeline behind the current music-to-dance and mixing tables of
# benchmarks/README.md (stop 46), end to end and resumable:
#   1. one backbone pretrained with both encoders and the frame-aligned music path
#      (conf/experiment/pretrain_joint_frame.yaml, 7,000 steps);
#   2. from it, the music-to-dance fine-tuning (finetune_music2dance_phase_mixed_long) and text-to-motion
#      fine-tunings on both Bandai-Namco splits (text2motion_standard / _compositional, 1,500 steps each);
#   3. benchmarks/music2dance.py: the dance table (best of 8 and beat refinement as rows of their own), then
#      alternating control with the standard text-to-motion fine-tuning reading the prompts and the music
#      fine-tuning reading the songs; the recognition protocol on both splits.
# The mixing's setting is chosen on real validation songs when VAL_MUSIC (default outputs/validation_music,
# made by benchmarks/validation_music.sh) holds audio files, else on the synthetic validation songs.
# Every training step resumes (run.resume=auto) and a finished stage is skipped (its finished.json),
# so the same command continues where a session's end cut it off.
# Usage: bash benchmarks/joint_pipeline.sh [OUT_DIR (default runs)] [extra overrides for every stage ...]
set -euo pipefail
OUT=${1:-runs}
shift || true
EXTRA=("$@")
VAL_MUSIC=${VAL_MUSIC:-outputs/validation_music}
run_stage() {  # run_stage NAME COMMAND... : skipped when OUT/NAME/finished.json exists
  local name=$1; shift
  if [[ -f "$OUT/$name/finished.json" ]]; then echo "$name: finished, skipped"; return; fi
  "$@" run.out_dir="$OUT" run.name="$name" "${EXTRA[@]}"
}
run_stage joint_frame_pretrain mofusion pretrain experiment=pretrain_joint_frame
PRE="$OUT/joint_frame_pretrain/checkpoints/last.ckpt"
run_stage joint_frame_music2dance mofusion finetune experiment=finetune_music2dance_phase_mixed_long init_from="$PRE"
for split in standard compositional; do
  run_stage "joint_frame_text2motion_$split" mofusion finetune experiment="text2motion_$split" init_from="$PRE"
done
M2D="$OUT/joint_frame_music2dance/checkpoints/last.ckpt"
T2M="$OUT/joint_frame_text2motion_standard/checkpoints/last.ckpt"
python benchmarks/music2dance.py --ckpt "$M2D" --synthetic-music clicks,band --long-seconds 0 --guidance 1 \
  --beat-refine --best-of 8 --out outputs/music2dance.md
VAL=()
shopt -s nullglob nocaseglob  # the audio the benchmark reads (music_benchmark.AUDIO_SUFFIXES), any case
songs=("$VAL_MUSIC"/*.{ogg,wav,flac,mp3})
shopt -u nullglob nocaseglob
if (( ${#songs[@]} )); then
  VAL=(--mix-val-music "$VAL_MUSIC")
else
  echo "$VAL_MUSIC: no validation songs (bash benchmarks/validation_music.sh); the mixing chooses on synthetic songs"
fi
python benchmarks/music2dance.py --ckpt "$M2D" --mix-ckpt "$T2M" --mix-coarse music --mix-music-ckpt "$M2D" \
  --synthetic-music band,clicks --long-seconds 0 --mix-only --best-of 4 --mix-coarse-anchor 0,1,2,4 "${VAL[@]}" \
  --out outputs/mixing.md
python benchmarks/text_recognition.py --split bandai \
  --ckpt "joint=$T2M" --out outputs/joint_text_recognition_bandai.md
python benchmarks/text_recognition.py --split bandai_compositional \
  --ckpt "joint=$OUT/joint_frame_text2motion_compositional/checkpoints/last.ckpt" \
  --out outputs/joint_text_recognition_bandai_compositional.md
