"""The skeleton adapter: identity at initialisation, exact round trips, gradients to Q and M."""

from __future__ import annotations

import pytest
import torch

from mofusion.data import procedural
from mofusion.geometry import euler_to_matrix
from mofusion.motion.features import FeatureSpec, Normalizer, encode
from mofusion.nn.adapter import MLPAdapter, SkeletonAdapter
from mofusion.skeleton import Motion, Skeleton, canonical_skeleton
from tests.conftest import bandai_files


def _canonical_features():
    m = procedural.generate(procedural.clip_spec(3, 0), 12.5).motion
    return encode(m).float()


def test_identity_at_initialisation_on_equal_groups():
    sk = canonical_skeleton()
    x = _canonical_features()
    norm = Normalizer.fit([x])
    ad = SkeletonAdapter(sk, sk, norm, norm)
    z = norm.normalize(x)
    assert not list(ad.mappings)  # equal group sizes: no mapping parameters
    assert torch.allclose(ad.encode(z), z, atol=1e-5) and torch.allclose(ad.decode(z), z, atol=1e-5)


def _spine_skeleton() -> Skeleton:
    """A canonical-like rig whose spine has 2 joints (Bandai-Namco's Spine, Chest) instead of 3."""
    sk = canonical_skeleton()
    drop = sk.index("spine2")
    keep = [j for j in range(sk.num_joints) if j != drop]
    remap = {old: new for new, old in enumerate(keep)}
    parents = []
    offsets = []
    for j in keep:
        p = sk.parents[j]
        off = sk.offsets[j].copy()
        if p == drop:
            off = off + sk.offsets[drop]
            p = sk.parents[drop]
        parents.append(remap[p] if p >= 0 else -1)
        offsets.append(off)
    return Skeleton([sk.joint_names[j] for j in keep], parents, offsets, name="two-spine")


def _native_features(skel: Skeleton, N=30, seed=0):
    g = torch.Generator().manual_seed(seed)
    R = euler_to_matrix(torch.rand(N, skel.num_joints, 3, generator=g, dtype=torch.float64) * 60 - 30, "ZYX")
    tr = skel.translations(N)
    tr[:, 0] = torch.tensor([0.0, 0.9, 0.0], dtype=torch.float64) + torch.linspace(0, 1, N)[:, None].double() * torch.tensor([0, 0, 1.0]).double()
    return encode(Motion(skel, R, tr, fps=12.5)).float()


def test_round_trip_with_a_full_column_rank_mapping_and_offsets():
    native = _spine_skeleton()
    x = _native_features(native)
    ad = SkeletonAdapter(native, canonical_skeleton(), Normalizer.fit([x]), None)
    assert list(ad.mappings) == ["spine"] and tuple(ad.mappings["spine"].shape) == (3, 2)
    with torch.no_grad():  # a random full-column-rank M and random rest offsets
        ad.mappings["spine"].copy_(torch.tensor([[1.0, 0.2], [0.3, 0.7], [-0.1, 1.1]]))
        Q = euler_to_matrix(torch.rand(native.num_joints, 3) * 180 - 90, "XYZ")
        ad.rest_offset.copy_(Q[..., :, :2].transpose(-1, -2).reshape(native.num_joints, 6))
    zn = (x - ad.src_mean) / ad.src_std
    y = ad.encode(zn)
    assert y.shape[-1] == FeatureSpec(22).dim
    assert torch.allclose(ad.decode(y), zn, atol=1e-4)


def test_padded_joints_come_out_as_identity_rotations():
    native = _spine_skeleton()
    x = _native_features(native)
    ad = SkeletonAdapter(native, canonical_skeleton())  # M = top-left identity: spine3 is padding
    y = ad.encode(x)
    spec = FeatureSpec(22)
    rot = y[..., spec.rotations].reshape(-1, 22, 6)
    s3 = canonical_skeleton().index("spine3")
    assert torch.allclose(rot[:, s3], torch.tensor([1.0, 0, 0, 0, 1, 0]).expand_as(rot[:, s3]), atol=1e-6)


def test_gradients_reach_q_and_m():
    native = _spine_skeleton()
    x = _native_features(native)
    ad = SkeletonAdapter(native, canonical_skeleton(), Normalizer.fit([x]), None)
    names = set(ad.adapter_params())
    assert names == {"rest_offset", "mappings.spine"}
    ad.encode(x).pow(2).mean().backward()
    assert ad.rest_offset.grad.abs().sum() > 0 and ad.mappings["spine"].grad.abs().sum() > 0
    ad.zero_grad()
    ad.decode(torch.randn(5, FeatureSpec(22).dim)).pow(2).mean().backward()
    assert ad.rest_offset.grad.abs().sum() > 0 and ad.mappings["spine"].grad.abs().sum() > 0


@pytest.mark.shared_data
def test_bandai_groups_and_alias_initialisation():
    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.skeleton.retarget import RetargetPlan

    m = load_bvh(bandai_files()[0])
    plan = RetargetPlan.fit(m.skeleton, [m])
    ad = SkeletonAdapter(m.skeleton, canonical_skeleton(), offset_init="retarget", mapping_init="alias", plan=plan)
    assert list(ad.mappings) == ["spine"]  # Spine, Chest -> spine1, spine2, spine3
    M = ad.mappings["spine"].detach()
    # the alias table maps spine1 <- Spine and spine3 <- Chest; spine2 has no native joint
    assert torch.equal(M, torch.tensor([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]))
    # offsets start at the retargeting's rest alignments (about 90 degrees for Bandai-Namco's arms)
    assert not torch.allclose(ad.rest_offset, torch.tensor([1.0, 0, 0, 0, 1, 0]).expand_as(ad.rest_offset))
    mlp = MLPAdapter(m.skeleton, canonical_skeleton())
    assert mlp.encode(torch.randn(2, FeatureSpec(m.skeleton.num_joints).dim)).shape == (2, 204)


def test_fitted_canonical_stats_standardise_the_mapped_frames_and_keep_the_round_trip():
    from mofusion.stages.common import set_adapter_stats

    native = _spine_skeleton()
    x = torch.cat([_native_features(native, seed=s) for s in range(4)])
    norm = Normalizer.fit([x])
    canon = Normalizer.fit([_canonical_features()])
    ad = SkeletonAdapter(native, canonical_skeleton(), norm, canon)
    with torch.no_grad():  # offsets an axis change away from the canonical rest pose, as on Bandai-Namco
        Q = euler_to_matrix(torch.tensor([[90.0, 0.0, 0.0]]).expand(native.num_joints, 3), "XYZ")
        ad.rest_offset.copy_(Q[..., :, :2].transpose(-1, -2).reshape(native.num_joints, 6))
    z = norm.normalize(x)
    set_adapter_stats(ad, norm, canon.mean, canon.std, "backbone", None)
    assert torch.equal(ad.tgt_mean, canon.mean)
    far = ad.encode(z).abs().max()
    set_adapter_stats(ad, norm, canon.mean, canon.std, "data", z)
    y = ad.encode(z)
    live = ad.tgt_std > 1e-2  # features that vary once mapped (the padding joint's do not)
    assert torch.allclose(y.mean(0), torch.zeros(y.shape[-1]), atol=1e-4)
    assert torch.allclose(y[:, live].std(0, unbiased=False), torch.ones(int(live.sum())), atol=1e-3)
    assert y.abs().max() < far  # with the backbone's statistics the mapped frames land far outside them
    assert torch.allclose(ad.decode(y), z, atol=1e-4)
    with pytest.raises(ValueError, match="canonical_stats"):
        set_adapter_stats(ad, norm, canon.mean, canon.std, "corpus", z)
    with pytest.raises(ValueError, match="native training frames"):
        set_adapter_stats(ad, norm, canon.mean, canon.std, "data", None)
