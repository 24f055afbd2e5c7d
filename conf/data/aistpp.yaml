# AIST++ dance: motions/<name>.pkl (smpl_poses, smpl_trans, smpl_scaling) at 60 fps, music in music_root.
root: null
music_root: null   # default: <root>/wav; <name>'s 5th field (mBR0) names <music_root>/mBR0.wav
fps: 60.0
weight: 1.0
