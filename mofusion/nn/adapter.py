"""Skeleton adapters: a dataset's native features <-> the canonical features the backbone was trained on.

:class:`SkeletonAdapter` (the paper's, eq. for R Q): features are denormalised, then per native
joint j the rotation R_j becomes ``R_j Q_j`` (a learnable rest offset, 6D parameters, identity at
start or the retargeting's rest alignment), then each topology group (root, legs, spine, arms,
head) maps its joints' parameters: the identity where both skeletons have the group at the same
size, else a learnable ``M`` (n_canonical x n_native) applied as ``M P`` on the way in and through
its pseudo-inverse on the way out. On rotations M acts on ``6D - identity 6D``, so padded joints
come out as the identity; joint positions map through the same M. The root position and velocity
pass through. On the way out ``R'_j`` becomes ``R'_j Q_j^-1``.

:class:`MLPAdapter`: the ablation's baseline, one linear layer in and one out.

Shapes: native features (..., N, D_native), canonical (..., N, D_canonical), both Z-normalised with
their own statistics (buffers of the adapter).
"""

from __future__ import annotations

import torch
from torch import nn

from mofusion.geometry import matrix_to_6d, sixd_to_matrix
from mofusion.geometry.rotations import IDENTITY_6D as _IDENTITY_6D

IDENTITY_6D = torch.tensor(_IDENTITY_6D)
from mofusion.configs import AdapterConfig
from mofusion.errors import ConfigError
from mofusion.motion.features import FeatureSpec, Normalizer
from mofusion.skeleton.canonical import canonical_skeleton
from mofusion.skeleton.retarget import RetargetPlan
from mofusion.skeleton.skeleton import GROUP_NAMES, Skeleton


def _norm_buffers(module: nn.Module, prefix: str, norm: Normalizer | None, dim: int) -> None:
    mean = norm.mean.clone().float() if norm is not None else torch.zeros(dim)
    std = norm.std.clone().float() if norm is not None else torch.ones(dim)
    module.register_buffer(f"{prefix}_mean", mean)
    module.register_buffer(f"{prefix}_std", std)


class SkeletonAdapter(nn.Module):
    """Native skeleton ``source`` <-> canonical skeleton ``target`` (see the module docstring).

    ``offset_init``: "identity" or "retarget" (Q_j from ``plan``, a fitted
    :class:`~mofusion.skeleton.retarget.RetargetPlan`: the rest alignment of the canonical joint each
    native joint maps to). ``mapping_init``: "alias" (M[i, k] = 1 where the alias table maps canonical
    joint i to native joint k of the group, needs ``plan``) or "identity" (the top-left block).
    """

    def __init__(self, source: Skeleton, target: Skeleton, source_norm: Normalizer | None = None,
                 target_norm: Normalizer | None = None, offset_init: str = "identity",
                 mapping_init: str = "identity", plan=None):
        super().__init__()
        self.source, self.target = source, target
        self.src_spec, self.tgt_spec = FeatureSpec(source.num_joints), FeatureSpec(target.num_joints)
        _norm_buffers(self, "src", source_norm, self.src_spec.dim)
        _norm_buffers(self, "tgt", target_norm, self.tgt_spec.dim)
        offsets = IDENTITY_6D.expand(source.num_joints, 6).clone().float()
        if offset_init == "retarget":
            if plan is None:
                raise ValueError("offset_init='retarget' needs the fitted retargeting plan")
            # the plan aligns global frames, G_t = G_s W_t, so a local rotation maps as
            # R_t = W_parent^T R_s W_t; at the native rest pose (R_s = I) that is W_parent^T W_t, the offset
            # a right-multiplied Q can hold exactly there (and approximately around it)
            W = plan.alignment.float()
            for t, s in plan.mapping.items():
                p = target.parents[t]
                Q = W[t] if p < 0 else W[p].T @ W[t]
                offsets[s] = matrix_to_6d(Q)
        elif offset_init != "identity":
            raise ValueError(f"offset_init must be 'identity' or 'retarget', got {offset_init!r}")
        self.rest_offset = nn.Parameter(offsets)
        self.groups: list[tuple[str, list[int], list[int]]] = []
        self.mappings = nn.ParameterDict()
        sg, tg = source.groups, target.groups
        for name in GROUP_NAMES:
            s_idx, t_idx = list(sg[name]), list(tg[name])
            if not s_idx and not t_idx:
                continue
            self.groups.append((name, s_idx, t_idx))
            if len(s_idx) == len(t_idx):
                continue
            M = torch.zeros(len(t_idx), len(s_idx))
            if mapping_init == "alias" and plan is not None:
                for i, t in enumerate(t_idx):
                    s = plan.mapping.get(t)
                    if s in s_idx:
                        M[i, s_idx.index(s)] = 1.0
            elif mapping_init in ("identity", "alias"):
                k = min(M.shape)
                M[:k, :k] = torch.eye(k)
            else:
                raise ValueError(f"mapping_init must be 'identity' or 'alias', got {mapping_init!r}")
            self.mappings[name] = nn.Parameter(M)

    #: decode(encode(x)) = x (M has full column rank), so encode(decode(.)) projects onto the adapter's image
    projects = True

    def adapter_params(self) -> dict[str, nn.Parameter]:
        """The trainable parameters by name: ``rest_offset`` and ``mappings.<group>``."""
        return dict(self.named_parameters())

    # ------------------------------------------------------------------ group mapping
    def _map(self, P: torch.Tensor, inverse: bool) -> torch.Tensor:
        """(..., J_from, C) -> (..., J_to, C) group by group (M or its pseudo-inverse, or the identity)."""
        J_to = self.source.num_joints if inverse else self.target.num_joints
        out = P.new_zeros(*P.shape[:-2], J_to, P.shape[-1])
        for name, s_idx, t_idx in self.groups:
            src, dst = (t_idx, s_idx) if inverse else (s_idx, t_idx)
            block = P[..., src, :]
            if name in self.mappings:
                M = self.mappings[name]
                W = torch.linalg.pinv(M) if inverse else M
                block = torch.einsum("ij,...jc->...ic", W.to(P.dtype), block)
            out[..., dst, :] = block
        return out

    def _rotations_to(self, x: torch.Tensor, spec_from: FeatureSpec, inverse: bool) -> torch.Tensor:
        lead = x.shape[:-1]
        rot6 = x[..., spec_from.rotations].reshape(*lead, spec_from.num_joints, 6)
        ident = IDENTITY_6D.to(x)
        Q = sixd_to_matrix(self.rest_offset.to(x.dtype))
        if not inverse:
            R = sixd_to_matrix(rot6) @ Q
            return self._map(matrix_to_6d(R) - ident, inverse=False) + ident
        mapped = self._map(rot6 - ident, inverse=True) + ident
        return matrix_to_6d(sixd_to_matrix(mapped) @ Q.transpose(-1, -2))

    def _convert(self, x: torch.Tensor, inverse: bool) -> torch.Tensor:
        sf, st = (self.tgt_spec, self.src_spec) if inverse else (self.src_spec, self.tgt_spec)
        lead = x.shape[:-1]
        rot = self._rotations_to(x, sf, inverse)
        pos = self._map(x[..., sf.positions].reshape(*lead, sf.num_joints, 3), inverse)
        out = x.new_zeros(*lead, st.dim)
        out[..., st.root_position] = x[..., sf.root_position]
        out[..., st.rotations] = rot.reshape(*lead, -1)
        out[..., st.positions] = pos.reshape(*lead, -1)
        out[..., st.root_velocity] = x[..., sf.root_velocity]
        return out

    @torch.no_grad()
    def fit_target_stats(self, x: torch.Tensor, std_floor: float = 1e-2) -> None:
        """Fit the canonical-side statistics to native data mapped in: ``x`` native normalised features
        (..., D_native), any number of frames.

        The backbone's own statistics describe the canonical corpus. Native rotations mapped through rest
        offsets that cannot absorb an axis change (a right-multiplied Q leaves the parent's frame as it is)
        can land far outside them, so the backbone's input layer sees some features far from their trained
        scale and the loss, taken after decode, reaches them through a tiny gradient. Z-normalising the
        mapped features with their own statistics keeps every input near unit scale; the backbone still
        reads each feature in the slot it was trained on. Measured effect: benchmarks/README.md, "The
        adapter's canonical statistics"."""
        with torch.autocast(device_type=x.device.type, enabled=False):
            raw = self._convert(x.float().reshape(-1, x.shape[-1]) * self.src_std + self.src_mean, inverse=False)
            self.tgt_mean.copy_(raw.double().mean(0).float())
            self.tgt_std.copy_(raw.double().std(0, unbiased=False).clamp_min(std_floor).float())

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Native normalised features (..., N, D_native) -> canonical normalised (..., N, D_canonical).

        Runs in float32 even under autocast: 6D rotations and the pseudo-inverse need the precision."""
        with torch.autocast(device_type=x.device.type, enabled=False):
            raw = x.float() * self.src_std + self.src_mean
            return (self._convert(raw, inverse=False) - self.tgt_mean) / self.tgt_std

    def decode(self, x: torch.Tensor) -> torch.Tensor:
        """Canonical normalised features (the x0 prediction) -> native normalised features (float32)."""
        with torch.autocast(device_type=x.device.type, enabled=False):
            raw = x.float() * self.tgt_std + self.tgt_mean
            return (self._convert(raw, inverse=True) - self.src_mean) / self.src_std


class MLPAdapter(nn.Module):
    """The ablation baseline: one linear layer native -> canonical, one canonical -> native."""

    #: two independent layers: encode(decode(.)) is not a projection
    projects = False

    def __init__(self, source: Skeleton, target: Skeleton):
        super().__init__()
        ds, dt = FeatureSpec(source.num_joints).dim, FeatureSpec(target.num_joints).dim
        self.inp, self.out = nn.Linear(ds, dt), nn.Linear(dt, ds)

    def adapter_params(self) -> dict[str, nn.Parameter]:
        return dict(self.named_parameters())

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.inp(x)

    def decode(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(x)


def build_adapter(cfg: AdapterConfig, skeleton: Skeleton) -> nn.Module:
    """The one constructor of adapters, from the typed config, for the native ``skeleton`` onto the
    canonical one. The skeleton adapter's retargeting plan (its ``retarget`` rest-offset init and its
    ``alias`` mapping init) is fitted here, on the skeleton alone."""
    if cfg.kind == "skeleton":
        plan = RetargetPlan.fit(skeleton) if cfg.offset_init == "retarget" or cfg.mapping_init == "alias" else None
        return SkeletonAdapter(skeleton, canonical_skeleton(), offset_init=cfg.offset_init,
                               mapping_init=cfg.mapping_init, plan=plan)
    if cfg.kind == "mlp":
        return MLPAdapter(skeleton, canonical_skeleton())
    raise ConfigError(f"adapter.kind={cfg.kind!r}: valid kinds are skeleton, mlp (and none for fine-tuning)")
