# the paper's 250M: 12 layers, 16 heads, hidden 1024; FFN 6144 reaches about 253M (4x width gives about 201M)
layers: 12
heads: 16
width: 1024
ffn: 6144
