"""Metrics: zero on identical inputs, hand-computed cases, an independent NPSS, masks, DDP."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mofusion.metrics import APE, AVE, L2P, L2Q, NPSS, BestOfK, FootSkating
from mofusion.skeleton import canonical_skeleton

SK = canonical_skeleton()


def _standing(N=12):
    """A standing canonical pose (rest positions, feet on the floor), facing +Z, repeated N frames."""
    rest = torch.as_tensor(SK.rest_positions())
    rest = rest - torch.tensor([0.0, float(rest[:, 1].min()), 0.0])
    return rest.expand(N, -1, -1).clone()


def test_identical_inputs_give_zero():
    g = torch.Generator().manual_seed(0)
    q = torch.nn.functional.normalize(torch.randn(3, 10, 22, 4, generator=g), dim=-1)
    p = torch.randn(3, 10, 22, 3, generator=g)
    for m, args in ((L2Q(), (q, q)), (L2P(torch.zeros(66), torch.ones(66)), (p, p)), (NPSS(), (q, q))):
        m.update(*args)
        assert float(m.compute()) == 0.0
    for M in (APE, AVE):
        m = M(SK)
        m.update(p, p, [10, 7, 4])
        assert all(float(v) == 0.0 for v in m.compute().values())


def test_l2q_l2p_by_hand_and_masks():
    pred = torch.zeros(1, 3, 1, 4)
    true = torch.zeros(1, 3, 1, 4)
    pred[..., 0] = 1.0
    true[..., 1] = 1.0
    true[0, 2] = pred[0, 2]  # the last frame agrees
    m = L2Q()
    m.update(pred, true)
    assert float(m.compute()) == pytest.approx(2 * math.sqrt(2) / 3)
    m = L2Q()
    m.update(pred, true, mask=torch.tensor([[True, True, False]]))
    assert float(m.compute()) == pytest.approx(math.sqrt(2))
    P = L2P(mean=torch.tensor([1.0, 0.0, 0.0]), std=torch.tensor([2.0, 2.0, 2.0]))
    P.update(torch.tensor([[[[3.0, 0.0, 0.0]]]]), torch.tensor([[[[1.0, 0.0, 0.0]]]]))
    assert float(P.compute()) == pytest.approx(1.0)
    # a padded batch equals the unpadded one
    g = torch.Generator().manual_seed(1)
    a, b = torch.randn(2, 7, 22, 4, generator=g), torch.randn(2, 7, 22, 4, generator=g)
    one, two = L2Q(), L2Q()
    one.update(a[:1, :5], b[:1, :5])
    one.update(a[1:], b[1:])
    mask = torch.ones(2, 7, dtype=torch.bool)
    mask[0, 5:] = False
    two.update(a, b, mask)
    assert torch.allclose(one.compute(), two.compute())


def reference_npss(gt, pred):
    """The LaFAN1 benchmark's fast_npss, in plain numpy: (B, T, D) arrays."""
    gt_f, pr_f = np.real(np.fft.fft(gt, axis=1)), np.real(np.fft.fft(pred, axis=1))
    gt_p, pr_p = np.square(gt_f), np.square(pr_f)
    gt_tot, pr_tot = np.sum(gt_p, axis=1), np.sum(pr_p, axis=1)
    gt_n, pr_n = gt_p / gt_tot[:, np.newaxis, :], pr_p / pr_tot[:, np.newaxis, :]
    cdf_gt, cdf_pr = np.cumsum(gt_n, axis=1), np.cumsum(pr_n, axis=1)
    emd = np.linalg.norm(cdf_pr - cdf_gt, ord=1, axis=1)
    return np.average(emd, weights=gt_tot)


def test_npss_matches_the_reference_and_accumulates_over_batches():
    rng = np.random.default_rng(0)
    gt = rng.normal(size=(6, 30, 22, 4))
    pr = gt + 0.3 * rng.normal(size=gt.shape)
    ref = reference_npss(gt.reshape(6, 30, -1), pr.reshape(6, 30, -1))
    m = NPSS()
    m.update(torch.tensor(pr[:4]), torch.tensor(gt[:4]))
    m.update(torch.tensor(pr[4:]), torch.tensor(gt[4:]))  # over the whole test set, not per batch
    assert float(m.compute()) == pytest.approx(ref, rel=1e-6)


def test_ape_ave_by_hand():
    """The prediction walks forward at v per frame where the truth stands still."""
    L, v = 12, 0.05
    true = _standing(L)
    pred = true.clone()
    pred[..., 2] += v * torch.arange(L, dtype=true.dtype)[:, None]  # forward is +Z
    ape, ave = APE(SK), AVE(SK)
    ape.update(pred[None], true[None], [L])
    ave.update(pred[None], true[None], [L])
    a, b = ape.compute(), ave.compute()
    drift = v * (L - 1) / 2  # mean over frames of v * t
    var = v * v * L * (L + 1) / 12  # unbiased variance of v * t, t = 0..L-1
    assert float(a["APE_root"]) == pytest.approx(drift, rel=1e-5)
    assert float(a["APE_traj"]) == pytest.approx(drift, rel=1e-5)
    assert float(a["APE_joints"]) == pytest.approx(drift, rel=1e-5)
    assert float(a["APE_pose"]) == pytest.approx(0.0, abs=1e-6)
    # AVE compares per-coordinate variances, so it depends on the axes: the canonical rest pose faces
    # +Z only to about 1 degree (its hips are not exactly symmetric), hence 1e-3
    assert float(b["AVE_traj"]) == pytest.approx(var, rel=1e-3)
    assert float(b["AVE_root"]) == pytest.approx(var, rel=1e-3)
    assert float(b["AVE_joints"]) == pytest.approx(var, rel=1e-3)
    assert float(b["AVE_pose"]) == pytest.approx(0.0, abs=1e-9)


def test_ape_is_frame_weighted_and_ave_sequence_weighted():
    true = torch.stack([_standing(16), _standing(16)])
    pred = true.clone()
    pred[0, :, :, 2] += 0.01 * torch.arange(16.0)[:, None]
    pred[1, :, :, 2] += 0.02 * torch.arange(16.0)[:, None]
    ape = APE(SK)
    ape.update(pred, true, [16, 8])
    d0, d1 = 0.01 * 15 * 16 / 2, 0.02 * 7 * 8 / 2  # summed drifts
    assert float(ape.compute()["APE_traj"]) == pytest.approx((d0 + d1) / 24, rel=1e-5)
    ave = AVE(SK)
    ave.update(pred, true, [16, 8])
    v0, v1 = 0.01**2 * 16 * 17 / 12, 0.02**2 * 8 * 9 / 12
    assert float(ave.compute()["AVE_traj"]) == pytest.approx((v0 + v1) / 2, rel=1e-3)


def test_temos_literal_heading_reads_the_next_joints():
    from mofusion.metrics.text import _heading_joints

    lh, rh, ls, rs = _heading_joints(SK)
    assert _heading_joints(SK, "temos") == (lh + 1, rh + 1, ls + 1, rs + 1)
    with pytest.raises(ValueError, match="heading must be"):
        _heading_joints(SK, "nose")


def test_floor_is_temos_softmin_in_native_units():
    from mofusion.metrics.text import temos_floor

    y = torch.tensor([3.0, 1.0, 2.0])
    assert float(temos_floor(y)) == pytest.approx(1.0 - math.log(0.5 + math.exp(1.0 - 3.0)))
    # in millimetres the log term is negligible, in metres it is not: the unit matters
    mm = float(temos_floor(y * 1000)) / 1000
    assert mm == pytest.approx(1.0 - math.log(0.5 + math.exp(-2000.0)) / 1000)


def test_best_of_k_takes_the_minimum_per_variant():
    true = _standing(10)[None]
    a = true.clone()
    a[..., 2] += 0.05 * torch.arange(10.0)[:, None]  # a walks off: bad trajectory, perfect pose
    b = true.clone()
    b[:, :, 16:, 1] += 0.2  # b raises its arms: perfect trajectory, bad pose
    best = BestOfK(APE(SK))
    best.update(torch.stack([a, b]), true, [10])
    r = best.compute()
    assert float(r["APE_traj"]) == pytest.approx(0.0, abs=1e-6) and float(r["APE_pose"]) == pytest.approx(0.0, abs=1e-6)
    only_a = APE(SK)
    only_a.update(a, true, [10])
    assert float(only_a.compute()["APE_traj"]) > 0.1
    # TEMOS's published compute_best: one sample (the lowest APE root) gives every variant
    temos = BestOfK(APE(SK), select="APE_root")
    temos.update(torch.stack([a, b]), true, [10])
    r2 = temos.compute()
    assert float(r2["APE_root"]) == pytest.approx(0.0, abs=1e-6) and float(r2["APE_pose"]) > 0.05  # b was picked
    # compute() follows later updates (no stale cached result)
    best.update(torch.stack([a, a]), true, [10])
    assert float(best.compute()["APE_traj"]) > 0.0


def test_foot_skating_by_hand():
    feet = [7, 8, 10, 11]
    pos = _standing(20)[None].clone()
    m = FootSkating(feet, fps=10.0)
    m.update(pos)
    assert float(m.compute()["skate_ratio"]) == 0.0
    slide = pos.clone()
    slide[..., 0] += 0.1 * torch.arange(20.0)[:, None]  # 1 m/s at 10 fps, on the floor
    m = FootSkating(feet, fps=10.0)
    m.update(slide)
    r = m.compute()
    assert float(r["skate_ratio"]) == pytest.approx(1.0) and float(r["skid_speed"]) == pytest.approx(1.0)
    m = FootSkating(feet, fps=10.0, speed=2.0)
    m.update(slide)
    assert float(m.compute()["skate_ratio"]) == 0.0  # under the speed threshold
    # feet above the height threshold do not skate: lift the right foot 0.2 m, slide only it
    one = pos.clone()
    one[:, :, [8, 11], 1] += 0.2
    one[:, :, [8, 11], 0] += 0.1 * torch.arange(20.0)[:, None]
    m = FootSkating(feet, fps=10.0)
    m.update(one)
    assert float(m.compute()["skate_ratio"]) == 0.0
    # padding changes nothing: the same sliding clip, padded with zeros and masked
    half = slide.clone()
    half[:, 10:] = 0.0
    mask = torch.zeros(1, 20, dtype=torch.bool)
    mask[:, :10] = True
    a, b = FootSkating(feet, fps=10.0), FootSkating(feet, fps=10.0)
    a.update(slide[:, :10])
    b.update(half, mask)
    assert {k: float(v) for k, v in a.compute().items()} == {k: float(v) for k, v in b.compute().items()}


def _ddp_worker(rank, world, port, out):
    import torch.distributed as dist

    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=world)
    g = torch.Generator().manual_seed(0)
    q1, q2 = torch.randn(4, 8, 22, 4, generator=g), torch.randn(4, 8, 22, 4, generator=g)
    p1, p2 = torch.randn(4, 8, 22, 3, generator=g), torch.randn(4, 8, 22, 3, generator=g)
    sl = slice(rank * 2, rank * 2 + 2)
    ms = {"l2q": L2Q(), "npss": NPSS(), "ape": APE(SK)}
    ms["l2q"].update(q1[sl], q2[sl])
    ms["npss"].update(q1[sl], q2[sl])
    ms["ape"].update(p1[sl], p2[sl], [8, 6])
    res = {k: (m.compute() if k != "ape" else m.compute()["APE_joints"]) for k, m in ms.items()}
    if rank == 0:
        torch.save({k: float(v) for k, v in res.items()}, out)
    dist.destroy_process_group()


@pytest.mark.slow
def test_two_process_ddp_equals_single_process(tmp_path):
    import socket

    import torch.multiprocessing as mp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "ddp.pt"
    mp.spawn(_ddp_worker, args=(2, port, str(out)), nprocs=2, join=True)
    ddp = torch.load(out)
    g = torch.Generator().manual_seed(0)
    q1, q2 = torch.randn(4, 8, 22, 4, generator=g), torch.randn(4, 8, 22, 4, generator=g)
    p1, p2 = torch.randn(4, 8, 22, 3, generator=g), torch.randn(4, 8, 22, 3, generator=g)
    l2q, npss, ape = L2Q(), NPSS(), APE(SK)
    l2q.update(q1, q2)
    npss.update(q1, q2)
    ape.update(p1, p2, [8, 6, 8, 6])
    assert ddp["l2q"] == pytest.approx(float(l2q.compute()), rel=1e-6)
    assert ddp["npss"] == pytest.approx(float(npss.compute()), rel=1e-6)
    assert ddp["ape"] == pytest.approx(float(ape.compute()["APE_joints"]), rel=1e-6)
