# one device, whatever is there (GPU if present, else CPU)
accelerator: auto
devices: 1
strategy: auto
