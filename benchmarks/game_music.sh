# Sourced by validation_music.sh and training_music.sh: the eight free Debian game-music packages (Kenta Cho's
# shooters; their licences are in /usr/share/doc/PKG-data/copyright) and game_tracks PKG, which prints a
# package's music tracks (Ogg files over 200 kB) one a line, sorted by path (C collation). A missing package
# ends the calling script with the apt-get line that installs it.
export LC_ALL=C
games=(gunroar mu-cade noiz2sa parsec47 rrootage titanion torus-trooper tumiki-fighters)
for pkg in "${games[@]}"; do
  [ -d "/usr/share/games/$pkg" ] || { echo "/usr/share/games/$pkg: missing (apt-get install $pkg-data)" >&2; exit 1; }
done
game_tracks() { find "/usr/share/games/$1" -name '*.ogg' -size +200k | sort; }
