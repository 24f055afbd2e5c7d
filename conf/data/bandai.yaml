# Bandai-Namco Research motion datasets 1 and 2 (BVH, 30 fps, centimetres, Y up).
# Options and their defaults: BandaiConfig (mofusion/data/sources/bandai.py): datasets [1, 2];
# split bandai (conf/splits/bandai.yaml: dataset-2 take 006 test, take 005 val); root null reads
# $MOFUSION_DATA/bandai-namco, else ../shared/data/bandai-namco.
