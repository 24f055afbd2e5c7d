# The paper's skeleton adapter: rest offsets Q (from the retargeting's rest alignment) and group mappings M
# (from the alias table) where group sizes differ. The canonical side is Z-normalised with the native
# training frames mapped in ("data"): with the pretraining corpus's statistics ("backbone") Bandai-Namco's
# mapped rotations reached |z| = 155 and the warm-up's validation loss stayed at 95 (0.77 with "data").
