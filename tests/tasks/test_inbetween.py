"""In-betweening layout helpers: facing a frame and back, blanking leaky velocities, --keep parsing."""

from __future__ import annotations

import math

import pytest
import torch

from mofusion.motion.features import FeatureSpec, encode, yaw_matrix
from mofusion.skeleton.canonical import canonical_skeleton
from mofusion.skeleton.motion import Motion
from mofusion.tasks.inbetween import (
    blank_unknowable,
    face_frame,
    global_positions,
    known_mask,
    parse_keep,
    unface,
)


def _clip(seed=0, N=12):
    skel = canonical_skeleton()
    g = torch.Generator().manual_seed(seed)
    from mofusion.geometry import axis_angle_to_matrix

    rot = axis_angle_to_matrix(0.2 * torch.randn(N, skel.num_joints, 3, generator=g, dtype=torch.float64))
    # a yawed root so the heading is far from +X
    rot[:, 0] = yaw_matrix(torch.full((N,), 2.1, dtype=torch.float64)) @ rot[:, 0]
    trans = skel.translations(N, dtype=torch.float64)
    trans[:, 0] = torch.tensor([1.5, 0.9, -2.0], dtype=torch.float64) + 0.05 * torch.randn(N, 3, generator=g, dtype=torch.float64)
    return skel, encode(Motion(skel, rot, trans, fps=30.0)).double()


def test_face_frame_puts_the_frame_at_the_origin_facing_x_and_undoes():
    skel, x = _clip()
    raw = torch.stack([x, _clip(1)[1]])
    faced, facing = face_frame(raw, skel, frame=4)
    spec = FeatureSpec(skel.num_joints)
    assert torch.allclose(faced[:, 4, spec.root_position][:, [0, 2]], torch.zeros(2, 2, dtype=torch.float64), atol=1e-9)
    P = global_positions(faced[:, 4:5], skel)[:, 0]
    fwd = skel.forward(P)
    assert torch.allclose(fwd, torch.tensor([[1.0, 0, 0]] * 2, dtype=torch.float64), atol=1e-6)
    # heading-invariant slices are untouched; FK positions move rigidly
    assert torch.equal(faced[..., spec.positions], raw[..., spec.positions])
    assert torch.equal(faced[..., spec.root_velocity], raw[..., spec.root_velocity])
    back = unface(faced, skel, facing)
    assert torch.allclose(back, raw, atol=1e-9)
    d0 = (global_positions(raw, skel)[:, :, 3] - global_positions(raw, skel)[:, :, 7]).norm(dim=-1)
    d1 = (global_positions(faced, skel)[:, :, 3] - global_positions(faced, skel)[:, :, 7]).norm(dim=-1)
    assert torch.allclose(d0, d1, atol=1e-9)
    # batched equals unbatched
    one, _ = face_frame(raw[1:], skel, frame=4)
    assert torch.allclose(one, faced[1:], atol=1e-12)


def test_blank_unknowable_zeroes_only_the_borders_velocities():
    spec = FeatureSpec(3)
    x = torch.randn(1, 8, spec.dim)
    known = known_mask(1, 3, 4, 1)
    out = blank_unknowable(x, known, spec)
    v = spec.root_velocity
    assert torch.all(out[0, 2, v] == 0) and torch.all(out[0, 7, v] == 0)  # last context frame, last keyframe
    keep = [0, 1, 3, 4, 5, 6]
    assert torch.equal(out[0, keep], x[0, keep])
    assert torch.equal(out[..., : v.start], x[..., : v.start])


def test_parse_keep():
    assert parse_keep("0-2,5", 7).tolist() == [True, True, True, False, False, True, False]
    with pytest.raises(ValueError, match="outside"):
        parse_keep("0-9", 5)
    with pytest.raises(ValueError, match="is not a frame"):
        parse_keep("0-a", 5)
    assert math.isclose(float(parse_keep(" 1 , 3 ", 4).sum()), 2.0)
