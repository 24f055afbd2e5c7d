# about 4.5M parameters (with D = 204): CPU work, tests and the README's main job
layers: 4
heads: 4
width: 256
ffn: 1024
