"""How well one run's validation ranks alternating control's cells against another run's test.

``benchmarks/music2dance.py --mix-test-every`` tests every (setting, gamma) cell and ranks them against its own
validation (``mixing.agreement`` in its JSON). This command ranks them against another run's validation
instead, with the same checkpoints, settings, gammas and seeds but other validation songs (for example the
synthetic band songs against a folder of real ones, ``--mix-val-music``): each cell's two margins
(``music_benchmark.mixing_margin``), their Spearman rank correlation, the cell best on test, and the rank on
test of the cell that validation chooses (``music_benchmark.margin_agreement``).

Usage: python benchmarks/mixing_agreement.py --validation VAL.json --test TEST.json [--out agreement.md]
       VAL.json: a music2dance.py JSON with several settings (mixing.validation_by_setting);
       TEST.json: one run with --mix-test-every (mixing.test_by_setting).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _section(path: str, key: str) -> dict:
    try:
        mix = json.loads(Path(path).read_text())["mixing"]
        return mix[key]
    except FileNotFoundError:
        raise SystemExit(f"{path}: no such file") from None
    except json.JSONDecodeError as e:
        raise SystemExit(f"{path}: not JSON ({e.msg}, line {e.lineno})") from None
    except (KeyError, TypeError):
        raise SystemExit(f"{path}: no mixing.{key} (a benchmarks/music2dance.py JSON with "
                         f"{'--mix-test-every' if key == 'test_by_setting' else 'several mixing settings'})") from None


def _gammas(rows: dict) -> list[float]:
    return sorted(float(k.split("=", 1)[1]) for k in rows if k.startswith("gamma="))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--validation", required=True, help="a music2dance.py JSON: mixing.validation_by_setting")
    ap.add_argument("--test", required=True, help="a music2dance.py --mix-test-every JSON: mixing.test_by_setting")
    ap.add_argument("--out", default=None, help="also write the table here (markdown)")
    args = ap.parse_args(argv)

    from mofusion.evaluation import music_benchmark as mb
    from mofusion.utils.io import atomic_write_text

    vals, tests = _section(args.validation, "validation_by_setting"), _section(args.test, "test_by_setting")
    if set(vals) != set(tests):
        raise SystemExit(f"the runs' settings differ: validation {sorted(vals)}, test {sorted(tests)}")
    found = {tuple(_gammas(v["rows"])) for v in [*vals.values(), *tests.values()]}
    if len(found) != 1:
        raise SystemExit(f"the runs' gammas differ: {sorted(found)}")
    gs = list(found.pop())
    agree = mb.margin_agreement(vals, tests, gs)
    lines = [f"Validation: {args.validation}; test: {args.test}", "",
             "| setting | gamma | validation margin | test margin |", "| --- | --- | --- | --- |"]
    chosen = agree["chosen"]
    for c in agree["cells"]:
        b = "**" if (c["setting"], c["gamma"]) == (chosen["setting"], chosen["gamma"]) else ""
        lines.append(f"| {b}{c['setting']}{b} | {c['gamma']:g} | {c['validation_margin']:.2f} | {c['test_margin']:.2f} |")
    lines += ["", mb.agreement_summary(agree)]
    table = "\n".join(lines)
    print(table)
    if args.out:
        atomic_write_text(Path(args.out), table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
