#!/usr/bin/env bash
# The GPU check of issue 18 as one prepared script (about 9 minutes on one H100 after start-up):
#   1. benchmarks/gpu_check.py (paper MFU, small steps/s, an FSDP run loaded on CPU);
#   2. the size ablation's `small` rows, pretrained and scratch, on a carried Bandai-Namco pack.
# Prepare here:   python benchmarks/pack_bandai.py            (gpu_pack/, about 44 MB, gitignored)
# Run on device:  run(command="bash benchmarks/gpu_ablation.sh", carry=["gpu_pack"], timeout_s=590)
# Results come back under $OUT: gpu_check/, ablation/summary.md and each row's benchmark.
set -uo pipefail
OUT=${OUT:-/tmp/gpu_ablation}
mkdir -p "$OUT"
export MOFUSION_SHARED_DATA=$PWD/gpu_pack MOFUSION_CACHE=/tmp/mofusion_cache WANDB_MODE=offline
python -c "import torch; print(torch.__version__, torch.cuda.get_device_name(0))"
timeout 200 python benchmarks/gpu_check.py --out "$OUT/gpu_check" 2>&1 | tail -30
# the pack holds takes 001, 002 and 006 of dataset-2 only; steps sized for a few minutes on one GPU
timeout 330 python -m mofusion sweep experiment=ablation_size_pretrain sweep.presets=[small] \
  data.bandai.datasets=[2] trainer.accelerator=gpu trainer.devices=1 trainer.max_steps=600 optim.total_steps=600 \
  pipeline.warmup_steps=100 checkpoint.save_top_k=0 \
  'sweep.pretrain_overrides=["data=bandai","trainer.max_steps=1000","optim.total_steps=1000","data.bandai.datasets=[2]","checkpoint.save_top_k=0"]' \
  run.out_dir=/tmp/gpu_runs run.name=ablation trainer.enable_progress_bar=false 2>&1 | grep -v Warning | tail -40
# checkpoints stay on the device (hundreds of MB each); the tables, plots and row records come back
mkdir -p "$OUT/ablation"
cp /tmp/gpu_runs/ablation/summary.* /tmp/gpu_runs/ablation/*.png /tmp/gpu_runs/ablation/sweep.json "$OUT/ablation/" 2>/dev/null
for d in /tmp/gpu_runs/ablation/*_bench; do mkdir -p "$OUT/ablation/$(basename "$d")"; cp "$d"/*.json "$d"/*.md "$OUT/ablation/$(basename "$d")/" 2>/dev/null; done
cat "$OUT/ablation/summary.md" 2>/dev/null
