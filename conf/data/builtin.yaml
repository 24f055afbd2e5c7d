# The built-in procedural corpus on the canonical skeleton (no files; the default data).
num_clips: 1400
seed: 0
fps: 30.0
weight: 1.0
