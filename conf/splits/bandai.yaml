# Bandai-Namco held-out clips, used by every benchmark on this corpus.
# Patterns are shell globs on clip ids (the BVH stem); test is checked first, then val.
# test: dataset-2 take 006 of every (content, style) pair (70 clips);
# val:  dataset-2 take 005 (70 clips); train: everything else.
test: ["dataset-2_*_006"]
val: ["dataset-2_*_005"]
