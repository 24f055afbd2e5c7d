# No adapter: the data is on the backbone's (canonical) skeleton; the manual-retargeting baseline
kind: none
