# The recognition protocol's evaluator (the motion classifier of mofusion/evaluation/recognition.py)
# trains on this split's train clips: Bandai-Namco dataset-1 and dataset-2 takes 001-003. Every clip
# the text benchmarks score is one it never saw: take 006 (the standard split's test), take 005 (both
# splits' validation) and takes 004-006 of the compositional split's held-out pairs.
test: ["dataset-2_*_004", "dataset-2_*_005", "dataset-2_*_006"]
