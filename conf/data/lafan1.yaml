# Ubisoft LaFAN1 (BVH, 30 fps, cm). Split by subject: 1-4 train, 5 test (the in-betweening protocol).
