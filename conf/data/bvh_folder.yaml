# Any folder of BVH files, searched recursively; sidecar .txt/.json or one CSV for sentences.
# root: null reads $MOFUSION_DATA/cmu-xia, else ../shared/data/cmu-xia (the shared CMU clips).
root: null
labels_csv: null   # CSV with 'file' and 'text' columns, relative to root
convention: null   # force an alias table: bandai, cmu, lafan1, mixamo, smpl, kit, or one from `aliases`
aliases: null      # YAML of extra conventions {convention: {canonical joint: source joint}}
unit: null         # m, cm, mm, inch, cmu; null guesses from the skeleton's height
split: null        # no split file: validation is a hash-held-out fraction of clips
weight: 1.0
