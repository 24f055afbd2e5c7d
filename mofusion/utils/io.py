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


def write_table_and_json(out: str | os.PathLike, table: str, results: dict) -> Path:
    """A benchmark's markdown ``out`` and its JSON beside it (``out`` with .json), both written atomically."""
    import json

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, table + "\n")
    atomic_write_text(out.with_suffix(".json"), json.dumps(results, indent=1, default=float))
    return out
