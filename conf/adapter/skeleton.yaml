# The paper's skeleton adapter: rest offsets Q (from the retargeting's rest alignment) and group mappings M
# (from the alias table) where group sizes differ
kind: skeleton
offset_init: retarget
mapping_init: alias
