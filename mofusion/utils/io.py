"""Atomic file writes: write a temporary file beside the target, then rename.

A reader (or a crash) sees the old file or the new one, never half of one. Every writer of the
project goes through :func:`atomic_path`.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch


def _tmp(path: Path) -> Path:
    # the extension is kept last: writers that infer the format from it (matplotlib) still work
    return path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path`` (its folder created); on success rename it onto ``path``;
    in every case leave no temporary file behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_torch_save(obj, path) -> None:
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def atomic_np_save(path, array: np.ndarray) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.save(f, array)


def atomic_np_savez(path, **arrays) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)


def atomic_write_bytes(path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def table_json_paths(out: str | os.PathLike) -> tuple[Path, Path]:
    """A benchmark's ``--out`` as (markdown table, JSON) paths: the table at ``out`` and the JSON beside it (.json);
    an ``out`` that ends in .json keeps the JSON there and puts the table beside it (.md), so that neither file
    overwrites the other."""
    p = Path(out)
    return (p.with_suffix(".md"), p) if p.suffix.lower() == ".json" else (p, p.with_suffix(".json"))


def write_table_and_json(out: str | os.PathLike, table: str, results: dict) -> Path:
    """A benchmark's markdown table and its JSON at :func:`table_json_paths` of ``out``, both written atomically;
    returns the table's path."""
    import json

    table_path, json_path = table_json_paths(out)
    table_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(table_path, table + "\n")
    atomic_write_text(json_path, json.dumps(results, indent=1, default=float))
    return table_path
