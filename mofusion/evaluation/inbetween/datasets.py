"""Benchmark clips of any registered motion source: loaded through the source registry, split by
:func:`mofusion.data.splits.assign_split` (the source's split file or its own split), validation clips
left out. LaFAN1, Bandai-Namco or a new source are scored by the same code."""

from __future__ import annotations

from mofusion.data.config import source_config
from mofusion.data.source import DataError, source_class
from mofusion.data.splits import assign_split, load_split_file
from mofusion.evaluation.inbetween.protocol import ClipArrays, clip_arrays
from mofusion.skeleton.skeleton import Skeleton


def source_clips(name: str, root: str | None = None, held_out: str = "test",
                 **options) -> tuple[list[ClipArrays], list[ClipArrays], Skeleton, float]:
    """(train, test, skeleton, fps) of source ``name`` on its native skeleton (file units).

    ``held_out="val"`` scores the validation split instead (choosing options there keeps the test split
    unseen); the other held-out split is left out of both lists either way.

    ``root`` and ``options`` override the source's configuration (``conf/data/<name>.yaml``). The
    skeleton and fps are the first clip's: one topology per source, offsets travel with each clip's
    translations. Raises :class:`DataError` when the source has no test clips.
    """
    overrides = {**options, **({"root": str(root)} if root else {})}
    scfg = source_config(name, overrides)
    source = source_class(name)(scfg)
    rules = load_split_file(scfg.split) if getattr(scfg, "split", None) else None
    train, test, skel, fps = [], [], None, 30.0
    for item in source.items():
        clip = source.load(item)
        split = assign_split(clip.id, clip.split, rules)
        if split in ("val", "test") and split != held_out:
            continue
        if skel is None:
            skel, fps = clip.motion.skeleton, float(clip.motion.fps)
        (test if split == held_out else train).append(clip_arrays(clip.motion, clip.id))
    if not test or not train:
        raise DataError(f"{name}: the benchmark needs training and {held_out} clips under {source.root}; found "
                        f"{len(train)} and {len(test)} (the source's split decides)")
    return train, test, skel, fps


def facing_rule(name: str) -> str:
    """How a source's windows are turned to face +X: its ``benchmark_facing`` ("skeleton" or "lafan1")."""
    return getattr(source_class(name), "benchmark_facing", "skeleton")


def bandai_clips(root=None, split_file: str = "bandai"):
    """Bandai-Namco at 30 fps on its native skeleton (redundant root collapsed): (train, test, skeleton, fps)."""
    return source_clips("bandai", root, split=split_file)


def lafan1_clips(root, test_subjects=(5,)):
    """A folder in LaFAN1's layout (``<name>_subjectK.bvh``): ``test_subjects`` test, the others train."""
    return source_clips("lafan1", root, test_subjects=list(test_subjects))
