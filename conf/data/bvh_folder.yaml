# Any folder of BVH files, searched recursively; sidecar .txt/.json or one CSV for sentences.
# Options and their defaults: BvhFolderConfig (mofusion/data/sources/bvh_folder.py): labels_csv (a CSV
# with 'file' and 'text' columns, relative to root); convention (force an alias table: bandai, cmu,
# lafan1, mixamo, cc, unreal, smpl, kit, or one from `aliases`); aliases (a YAML of extra conventions);
# unit (m, cm, mm, inch, cmu; null guesses from the skeleton's height); split (null: validation is a
# hash-held-out fraction of clips). root null reads $MOFUSION_DATA/cmu-xia, else ../shared/data/cmu-xia.
