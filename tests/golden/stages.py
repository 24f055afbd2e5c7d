"""Golden values of the three stages, recorded before the stage-architecture refactor (issue 14) and
checked after it: the first 20 training losses of pretraining, adapter warm-up and in-betweening
fine-tuning on fixed seeds and a small Bandai-Namco subset, and L2Q / L2P / NPSS of the tiny fine-tuned
model on a few test windows. CPU, float32 everywhere (bf16 sampling off).

Regenerate only on purpose: ``python -m tests.golden.stages --write`` (writes ``stages.json`` beside
this file). The test ``tests/golden/test_stages.py`` runs :func:`compute` and compares within 1e-6.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

GOLDEN = Path(__file__).with_name("stages.json")
STEPS = 20
TINY_MODEL = ["model.layers=2", "model.width=64", "model.heads=4", "model.ffn=128"]


def _losses(run: Path) -> list[float]:
    rows = [r for r in csv.DictReader(open(run / "csv" / "metrics.csv")) if r.get("train/loss")]
    rows.sort(key=lambda r: int(r["step"]))
    return [float(r["train/loss"]) for r in rows]


def compute(tmp: Path, bandai_root: Path) -> dict:
    import torch

    from mofusion.evaluation import inbetween as ib
    from mofusion.run.config import compose
    from mofusion.run.inbetween import load_finetuned, run_finetune_inbetween
    from mofusion.run.pretrain import run_adapter_warmup, run_pretrain
    from mofusion.formats.bvh_motion import load_bvh

    torch.set_num_threads(2)
    common = [f"data.cache_dir={tmp / 'cache'}", f"run.out_dir={tmp / 'runs'}", "logger=csv",
              "trainer.log_every_n_steps=1", "trainer.accelerator=cpu", "trainer.enable_progress_bar=false",
              "trainer.precision=32-true", "data.prepare_workers=0", f"trainer.max_steps={STEPS}",
              f"optim.total_steps={STEPS}", "optim.warmup_steps=4", f"trainer.val_check_interval={STEPS}",
              "data.val_batches=1", "run.num_samples=0", "run.plot=false", "trainer.max_time=null"]
    bandai = ["data=bandai", f"data.root={bandai_root}", "data.bandai.max_clips=40", "data.fps=30",
              "data.min_frames=56", "data.max_frames=56", "data.batch_size=8"]
    pre = run_pretrain(compose([*TINY_MODEL, *bandai, *common, "run.name=pre"]))
    ck_pre = pre / "checkpoints" / "last.ckpt"
    warm = run_adapter_warmup(compose(["experiment=adapter_warmup", f"init_from={ck_pre}", *TINY_MODEL, *bandai,
                                       "data.skeleton=native", *common, "run.name=warm"]))
    ck_warm = warm / "checkpoints" / "last.ckpt"
    ft = run_finetune_inbetween(compose(["experiment=finetune_inbetween", f"init_from={ck_warm}", *TINY_MODEL, *bandai,
                                         "data.skeleton=native", "inbetween.bf16_sampling=false",
                                         "inbetween.sample_steps=3", *common, "run.name=ft"]))
    module = load_finetuned(ft / "checkpoints" / "last.ckpt")
    files = sorted(bandai_root.glob("dataset-2/data/*walk*normal*.bvh"))
    train = [ib.clip_arrays(load_bvh(f, unit="cm"), f.stem) for f in files[:4]]
    test = [ib.clip_arrays(load_bvh(f, unit="cm"), f.stem) for f in files[5:6]]
    skel = load_bvh(files[0], unit="cm").skeleton
    bench = ib.Benchmark.build(train, test, skel, 30.0, facing="skeleton")
    scores = bench.evaluate({"delta": ib.model_method(module, "delta", 0, steps=3)}, lengths=(5, 15))["delta"]
    return {
        "pretrain": _losses(pre), "adapter_warmup": _losses(warm), "finetune_inbetween": _losses(ft),
        "inbetween_scores": {m: {str(n): float(v) for n, v in scores[m].items()} for m in ("L2Q", "L2P", "NPSS")},
        "n_test_windows": int(bench.num_windows),
    }


def main() -> int:
    import tempfile

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help=f"write {GOLDEN.name}")
    ap.add_argument("--bandai", default=str(Path(__file__).resolve().parents[2].parent / "shared" / "data" / "bandai-namco"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        vals = compute(Path(tmp), Path(args.bandai))
    text = json.dumps(vals, indent=1)
    print(text)
    if args.write:
        GOLDEN.write_text(text + "\n")
        print(f"wrote {GOLDEN}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
