"""The one-way flow of the package: the import-linter contract in pyproject.toml, and no import cycle
anywhere, function-level imports counted (grimp reads every import statement)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_import_layers_contract_is_kept():
    r = subprocess.run([sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; "
                        "sys.argv = ['lint-imports', '--no-cache']; lint_imports_command()"],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert "KEPT" in r.stdout and "BROKEN" not in r.stdout, r.stdout[-3000:] + r.stderr[-2000:]


def test_no_import_cycles():
    import grimp

    g = grimp.build_graph("mofusion")
    adj = {m: sorted(g.find_modules_directly_imported_by(m)) for m in sorted(g.modules)}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in adj[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for m in adj:
        if m not in index:
            visit(m)
    assert not cycles, cycles
