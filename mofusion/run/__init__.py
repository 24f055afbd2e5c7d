"""Run machinery shared by every stage: composed configs, loggers, checkpoints, trainers."""
