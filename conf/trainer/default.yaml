# one device, whatever is there (GPU if present, else CPU)
devices: 1
