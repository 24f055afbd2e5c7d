# AIST++ dance: motions/<name>.pkl (smpl_poses, smpl_trans, smpl_scaling) at 60 fps, music in music_root.
