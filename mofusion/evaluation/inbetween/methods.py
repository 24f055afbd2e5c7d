"""Models as in-betweening methods: a fine-tuned module fills each query through the codec
(:func:`mofusion.motion.features.encode` / ``decode``), directly or through retargeting and back (the
manual baseline); and ``interp_blend``, Interp with zero-shot in-betweening's border blend."""

from __future__ import annotations

import time
from dataclasses import replace as dc_replace

import numpy as np
import torch

from mofusion.data.cache import PrepareOptions, fit_plans
from mofusion.data.source import source_class
from mofusion.evaluation.inbetween.protocol import (LENGTHS, METHODS, N_PAST, Benchmark, InbetweenQuery, Method,
                                                    as_quats, interpolation)
from mofusion.evaluation.inbetween.report import mean_over_seeds
from mofusion.geometry import quat_to_matrix
from mofusion.motion.features import FeatureSpec, decode, encode
from mofusion.skeleton.canonical import canonical_skeleton
from mofusion.skeleton.motion import Motion
from mofusion.skeleton.retarget import RetargetPlan, inverse_retarget, retarget


# ----------------------------------------------------------------------------- a fine-tuned model as a method
def query_motions(q: InbetweenQuery) -> tuple[list, torch.Tensor]:
    """The query as native clips of 10 + n + 1 frames (each window with its own offsets) and the known
    mask (B, 10 + n + 1). The gap frames hold Interp only so the codec has whole clips; they are
    unknown to the model (only the known frames' values are used)."""

    gq, groot = interpolation(q)
    quats = np.concatenate([q.context_quats, gq, q.target_quats], 1)
    root = np.concatenate([q.context_root, groot, q.target_root], 1)
    B, L = quats.shape[:2]
    R = quat_to_matrix(torch.as_tensor(quats, dtype=torch.float64))
    motions = []
    for b in range(B):
        trans = torch.as_tensor(q.offsets[b, 0], dtype=torch.float64).expand(L, -1, -1).clone()
        trans[:, 0] = torch.as_tensor(root[b])
        motions.append(Motion(q.skeleton, R[b], trans, fps=q.fps))
    known = torch.ones(B, L, dtype=torch.bool)
    known[:, N_PAST: N_PAST + q.n] = False
    return motions, known


def interpolation_blended(q: InbetweenQuery):
    """Interp, then the border blend that ends zero-shot in-betweening
    (:func:`mofusion.tasks.inbetween.meet_gap_borders`, ``ZeroShotTask.blend_s`` seconds): the gap meets the
    context continued at its last per-frame step. It scores what that step gives without a model, so a zero-shot
    row's gain over it is the model's."""
    from mofusion.tasks.edit import meet_borders
    from mofusion.tasks.inbetween import ZeroShotTask

    motions, _ = query_motions(q)
    span = range(N_PAST, N_PAST + q.n)
    joints = list(range(q.skeleton.num_joints))
    out = [meet_borders(m, m, joints, span, trajectory=True, blend_s=ZeroShotTask.blend_s) for m in motions]
    rot = torch.stack([m.rotations[span.start: span.stop] for m in out])
    root = torch.stack([m.translations[span.start: span.stop, 0] for m in out])
    return as_quats(rot.numpy()), root.numpy()


#: the baselines a benchmark run can name: the protocol's, and Interp with zero-shot in-betweening's border blend
BASELINES: dict[str, Method] = {**METHODS, "interp_blend": interpolation_blended}


def query_features(q: InbetweenQuery) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`query_motions` encoded: denormalised native features (B, 10 + n + 1, D) and the known mask."""

    motions, known = query_motions(q)
    return torch.stack([encode(m) for m in motions]).double(), known


def _fill_batched(module, raw: torch.Tensor, known: torch.Tensor, postprocessor: str, seed: int, n: int,
                  steps: int | None, batch_size: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(int(seed) * 1000 + n)
    return torch.cat([module.fill(raw[i: i + batch_size], known[i: i + batch_size], postprocessor, steps, g).cpu()
                      for i in range(0, raw.shape[0], batch_size)])


def model_method(module, postprocessor: str, seed: int, steps: int | None = None, batch_size: int = 256) -> Method:
    """A fine-tuned :class:`~mofusion.stages.finetune_inbetween.InbetweenFinetuneModule` as a protocol method:
    the query's known frames in, ``postprocessor`` in-painting, the gap's local quats and root (file units) out.
    Noise comes from a generator seeded with ``seed`` (per gap length), so rows differ only in the post-processor."""

    def method(q: InbetweenQuery):
        raw, known = query_features(q)
        spec = FeatureSpec(q.skeleton.num_joints)
        out = _fill_batched(module, raw, known, postprocessor, seed, q.n, steps, batch_size)[:, N_PAST: N_PAST + q.n]
        J = q.skeleton.num_joints
        rot6 = out[..., spec.rotations].reshape(*out.shape[:2], J, 6)
        root = out[..., spec.root_position] / q.skeleton.unit  # metres -> file units
        return as_quats(rot6.numpy()), root.numpy()

    return method


# ----------------------------------------------------------------------------- the manual-retargeting baseline
def manual_plans(data_cfg) -> dict:
    """Retargeting plans of the one source in ``data_cfg``, per rig signature, fitted as the prepared
    canonical corpus fits them (the same clips), so a manually retargeted model is scored through the
    same retargeting it was trained on."""

    (name, scfg), = data_cfg.sources.items()
    source = source_class(name)(scfg)
    return fit_plans(source, source.items(), PrepareOptions(skeleton="canonical"))


def manual_method(module, plans: dict, postprocessor: str, seed: int, steps: int | None = None,
                  batch_size: int = 256) -> Method:
    """The manual baseline as a protocol method: each native query is retargeted to the canonical skeleton
    (the rig's plan), filled by a model fine-tuned on retargeted clips (no adapter), and inverse-retargeted
    to the native skeleton. The inverse takes unmapped joints and segment corrections from the native
    Interp clip (known frames only), so nothing of the ground-truth gap is used."""
    canon = canonical_skeleton()

    def method(q: InbetweenQuery):
        natives, known = query_motions(q)
        feats, used = [], []
        for nat in natives:
            skel = dc_replace(q.skeleton, offsets=nat.translations[0].numpy().copy())
            skel.offsets[0] = q.skeleton.offsets[0]
            plan = plans.get(skel.signature())
            if plan is None:  # a rig the fitting clips missed: its rest pose alone fixes the plan
                plan = plans[skel.signature()] = RetargetPlan.fit(skel)
            nat.skeleton = skel
            used.append(plan)
            feats.append(encode(retarget(nat, plan)))
        out = _fill_batched(module, torch.stack(feats).double(), known, postprocessor, seed, q.n, steps, batch_size)
        rots, roots = [], []
        for b, nat in enumerate(natives):
            back = inverse_retarget(decode(out[b], canon, q.fps), used[b], reference=nat)
            rots.append(back.rotations[N_PAST: N_PAST + q.n])
            roots.append(back.translations[N_PAST: N_PAST + q.n, 0])
        return as_quats(torch.stack(rots).numpy()), torch.stack(roots).numpy()

    return method


def score_model(bench: Benchmark, module, postprocessors, seeds, lengths=LENGTHS, steps: int | None = None,
                plans: dict | None = None, label: str = "") -> dict:
    """A fine-tuned module's rows: per post-processor, :meth:`Benchmark.evaluate` (with detail) for each seed,
    averaged (:func:`mean_over_seeds`). ``plans`` (:func:`manual_plans`) scores a model without adapter through
    retargeting and back. Rows are named ``label/post`` (or ``post``); progress is printed per seed."""
    out = {}
    for post in postprocessors:
        runs = []
        for seed in seeds:
            method = (manual_method(module, plans, post, seed, steps) if plans is not None
                      else model_method(module, post, seed, steps))
            t0 = time.perf_counter()
            runs.append(bench.evaluate({post: method}, lengths, detail=True))
            r = runs[-1][post]
            print(f"{label or 'model'} {post} seed {seed}: " + ", ".join(
                f"n={n} L2Q {r['L2Q'][n]:.3f} L2P {r['L2P'][n]:.3f}" for n in lengths)
                + f" ({time.perf_counter() - t0:.0f} s)", flush=True)
        out[f"{label}/{post}" if label else post] = mean_over_seeds(runs)[post]
    return out
