#!/usr/bin/env bash
# A folder of real training songs for the music_folder source (conf/experiment/finetune_music2dance_real.yaml):
# every music track of the eight free Debian game-music packages that benchmarks/validation_music.sh reads,
# except the one track per package it takes for validation (the first by name, C collation). None of them
# is in ../shared/data/music (the test songs); benchmarks/music2dance.py refuses a test or validation song
# that is also in a checkpoint's training folder. The folder holds symlinks only.
# Needs (Debian / Ubuntu): apt-get install gunroar-data mu-cade-data noiz2sa-data parsec47-data rrootage-data \
#   titanion-data torus-trooper-data tumiki-fighters-data
# Usage: bash benchmarks/training_music.sh [DIR]   (default: outputs/training_music)
set -euo pipefail
dir=${1:-outputs/training_music}
source "$(dirname "${BASH_SOURCE[0]}")/game_music.sh"
mkdir -p "$dir"
n=0
for pkg in "${games[@]}"; do
  mapfile -t tracks < <(game_tracks "$pkg")
  (( ${#tracks[@]} > 1 )) || { echo "/usr/share/games/$pkg: no music track beyond the validation one" >&2; exit 1; }
  for f in "${tracks[@]:1}"; do  # the first is validation_music.sh's
    ln -sfn "$f" "$dir/${pkg}_$(basename "$f")"
    n=$((n + 1))
  done
done
echo "$dir: $n songs"
(cd "$dir" && sha256sum -- *.ogg)
