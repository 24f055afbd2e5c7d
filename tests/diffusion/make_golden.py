"""Regenerate tests/diffusion/golden_sampling.json (run only when the sampling algorithm changes on purpose)."""

import json
from pathlib import Path

from tests.diffusion.test_samplers import golden_run

if __name__ == "__main__":
    out = {name: golden_run(name).tolist() for name in ("ancestral_200", "respaced_20", "ddim_20")}
    path = Path(__file__).with_name("golden_sampling.json")
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")
