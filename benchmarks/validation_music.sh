#!/usr/bin/env bash
# A folder of real validation songs for `benchmarks/music2dance.py --mix-val-music DIR`: the first music track
# (by name, C collation) of eight free Debian game-music packages (Kenta Cho's shooters; their licences are in
# /usr/share/doc/PKG-data/copyright), none of them in ../shared/data/music. The folder holds symlinks only.
# Needs (Debian / Ubuntu): apt-get install gunroar-data mu-cade-data noiz2sa-data parsec47-data rrootage-data \
#   titanion-data torus-trooper-data tumiki-fighters-data
# Usage: bash benchmarks/validation_music.sh [DIR]   (default: outputs/validation_music)
set -euo pipefail
dir=${1:-outputs/validation_music}
source "$(dirname "${BASH_SOURCE[0]}")/game_music.sh"
mkdir -p "$dir"
for pkg in "${games[@]}"; do
  f=$(game_tracks "$pkg" | head -n 1)
  [ -n "$f" ] || { echo "/usr/share/games/$pkg: no music track" >&2; exit 1; }
  ln -sfn "$f" "$dir/${pkg}_$(basename "$f")"
done
echo "$dir: ${#games[@]} songs"
(cd "$dir" && sha256sum -- *.ogg)
