# A folder of real songs (any file libsndfile reads, directly in root), each cut into overlapping segments
# danced by the built-in corpus's procedural dancer on the song's tracked beats; every clip trains.
# Options and their defaults: MusicFolderConfig (mofusion/data/sources/music_folder.py): seconds (each
# segment's length, [lo, hi] s), hop (s between segment starts), skip_seconds (each song's intro),
# min_beats, beats ("song": tracked on the whole song; "segment": on the segment alone, which the clip
# carries, the dancer resting outside them), seed, fps. root null reads $MOFUSION_DATA/training_music;
# benchmarks/training_music.sh links a folder of free game music that shares no song with the validation or
# test songs.
