# about 51M parameters
layers: 12
heads: 8
width: 512
ffn: 2048
