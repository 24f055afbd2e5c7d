# KIT Motion-Language: <id>_mmm.xml motions (100 Hz, Z up, mm) with the MMM model; sentences and
# splits from a TMR-style annotations folder (annotations.json + splits/{train,val,test}.txt).
root: null          # default: ../shared/data/kit-ml/mmm-sample (one real motion)
annotations: null   # default: ../shared/data/kit-ml/annotations
model: null         # default: <root>/mmm_model.xml or <root>/mmm.xml
weight: 1.0
