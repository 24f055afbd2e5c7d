# KIT Motion-Language: <id>_mmm.xml motions (100 Hz, Z up, mm) with the MMM model; sentences and
# splits from a TMR-style annotations folder (annotations.json + splits/{train,val,test}.txt).
