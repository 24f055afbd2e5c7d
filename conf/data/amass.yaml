# AMASS .npz (poses, trans, mocap_framerate), Z up, through FK on the canonical (SMPL mean-shape) skeleton.
