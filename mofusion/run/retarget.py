"""``mofusion bvh retarget``: one clip onto the canonical skeleton, written as BVH and measured on the
file as written."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mofusion.motion.features import resample
from mofusion.skeleton.motion import Motion
from mofusion.formats.bvh_motion import load_bvh, save_bvh
from mofusion.skeleton.retarget import RetargetPlan, RetargetReport, measure_retarget, retarget


@dataclass
class RetargetedFile:
    """What :func:`retarget_file` made: the plan, the source clip (resampled like the output), the clip
    read back from the written file (joints matched by name to the canonical order), and its figures."""

    plan: RetargetPlan
    source: Motion
    written: Motion
    report: RetargetReport


def retarget_file(src: str | Path, out: str | Path, unit: str | float | None = None, fps: float | None = None,
                  source: Motion | None = None, plan: RetargetPlan | None = None) -> RetargetedFile:
    """Retarget ``src`` (or the already loaded ``source``), write ``out``, read it back and measure it.

    ``plan`` defaults to one fitted on this clip alone; pass a plan fitted on a whole rig's clips to get
    what the data pipeline gets. The report's bone-direction and floor figures are those of the file,
    so a writer that scrambled joints would show here, not only in a viewer.
    """
    motion = source if source is not None else load_bvh(src, unit=unit)
    plan = plan or RetargetPlan.fit(motion.skeleton, [motion])
    canon = retarget(motion, plan)
    if fps:
        canon, motion = resample(canon, fps), resample(motion, fps)
    save_bvh(out, canon)
    written = load_bvh(out, unit=plan.target.unit).conformed(plan.target, what=str(out))
    return RetargetedFile(plan, motion, written, measure_retarget(motion, plan, written))
