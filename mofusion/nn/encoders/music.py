"""Music condition tokens: frozen AIST++ features, a small trainable projection, frame-aligned positions.

What is frozen and what trains: the 35-d features (:mod:`mofusion.formats.music`, librosa) are computed
once and never see a gradient; the encoder's standardisation (per-feature mean and std, buffers set by
:meth:`MusicEncoder.fit`) is fixed; the linear projection to the denoiser's ``cond_dim`` trains with the
stage. Token k carries the music of motion frame k and the same sinusoidal position code (Vaswani et al.
2017), so cross-attention can align the two.

**Window standardisation** (``window_norm``). Real songs' timbre lies far from any synthetic training
music: their MFCCs sit 4-11 standard deviations from the built-in tracks' (benchmarks/README.md, stops 26
and 29), so the projection sees values it never trained on. With ``window_norm`` the onset envelope and
the MFCCs are standardised over each window's own frames (its masked mean and std) before the
projection: what remains is how the sound changes inside the window (where the onsets and the kick
are), not its level or its average timbre. Chroma (already normalised per frame) and the one-hot peaks
and beats keep the corpus standardisation.

**Blanked groups** (:meth:`MusicEncoder.blank`, fine-tuning's ``music2dance.group_drop``). A feature group
replaced by the encoder's mean standardises to 0, under either standardisation: the projection then gets
nothing from it. Blanking the envelope, MFCCs, chroma and peaks of some training windows, never the beats,
makes the model able to dance from the beat column alone: the one column that is the same kind of signal
(librosa's beat tracker) on synthetic and real songs, while their envelopes and timbre differ
(benchmarks/README.md, stop 31).

**Beat phase** (``beat_phase``, fine-tuning's ``music2dance.beat_phase``). The beat column is a sparse
impulse: to put a pose on every beat the model must infer the period from the distance between impulses,
and at tempos it never trained on it dances at half time (stops 31-32). With ``beat_phase`` each frame also
gets where it lies in the beat cycle, from the same column (:func:`beat_phase`): phi = 0 on a beat, rising
linearly to 1 at the next one, continued at the nearest period before the first beat and after the last
(``phase_ends="carry"``), or unknown there (``"rest"``: zero, its flag too), so a crop whose tracker stops
early, or a song whose last note decays, gives no beat clock where no beat was tracked. Its harmonics
(sin, cos of 2 pi phi and 4 pi phi) and a flag for windows with two beats or more go through a second,
zero-initialised projection, so a fine-tuning starts exactly at the pretrained encoder. This is
the beat-phase input of phase-based dance synthesis (e.g. Aristidou et al. 2022, "Rhythm is a Dancer"),
here derived from librosa's beats and nothing else.
"""

from __future__ import annotations

import torch
from torch import nn

from mofusion.formats.music import BEATS, CHROMA, ENVELOPE, MFCC, MUSIC_DIM, PEAKS
from mofusion.nn.denoiser import ConditionEncoder, sinusoid


#: standardised distance (|z|) past which music lies far outside what an encoder was fitted on: held-out
#: click tracks of the built-in corpus stay under 5 in every group (their onset envelope peaks at 4.8), while
#: the shared real songs' MFCCs reach 6 to 11 against them, and dances to those jump about
#: (benchmarks/README.md, stop 26)
FAR_Z = 6.0

#: the columns ``window_norm`` standardises over each window: the onset envelope and the MFCCs
WINDOW_COLUMNS = slice(ENVELOPE.start, MFCC.stop)
#: the groups :meth:`MusicEncoder.blank` may blank, in its ``drop`` columns' order; the beat column is never one
BLANK_GROUPS = (("envelope", ENVELOPE), ("mfcc", MFCC), ("chroma", CHROMA), ("peaks", slice(PEAKS, PEAKS + 1)))
#: the floor of a window's std (feature units): a column constant over a window is centred, not blown up
WINDOW_STD_FLOOR = 1e-2
#: :func:`beat_phase`'s width: sin and cos of 2 pi phi and of 4 pi phi, and the window's known-phase flag
PHASE_DIM = 5
#: :func:`beat_phase`'s ``ends``: the phase before the first beat and after the last carried on at the
#: nearest period, or unknown (zero, the flag too)
PHASE_ENDS = ("carry", "rest")


def beat_phase(feats: torch.Tensor, mask: torch.Tensor | None = None, ends: str = "carry") -> torch.Tensor:
    """(B, N, 35) raw features (their beat column one-hot) -> (B, N, :data:`PHASE_DIM`) float32: sin and cos of
    2 pi phi and 4 pi phi, then 1, where phi in [0, 1) is the frame's place in its beat interval: 0 on a beat,
    (n - b_k) / (b_{k+1} - b_k) between beats b_k < b_{k+1} (frames). ``ends="carry"``: continued at the first
    interval's period before the first beat and at the last one's after the last beat; ``"rest"``: all zeros
    there, the flag too. A window with fewer than two beats among its valid frames (``mask`` (B, N) bool;
    None: all) has no period: all zeros, the flag too."""
    if ends not in PHASE_ENDS:
        raise ValueError(f"beat_phase: ends={ends!r}; valid: {', '.join(PHASE_ENDS)}")
    B, N = feats.shape[:2]
    beats = feats[..., BEATS].float() > 0.5
    if mask is not None:
        beats = beats & mask.bool().to(beats.device)
    n = torch.arange(N, device=feats.device).expand(B, N)
    none_before, none_after = torch.full((B, 1), -1, device=n.device), torch.full((B, 1), N, device=n.device)
    prev = torch.where(beats, n, -1).cummax(1).values  # the last beat at or before each frame (-1: none)
    at_or_after = torch.where(beats, n, N).flip(1).cummin(1).values.flip(1)  # the first at or after (N: none)
    after = torch.cat([at_or_after[:, 1:], none_after], 1)  # the first beat strictly after each frame
    before = torch.cat([none_before, prev[:, :-1]], 1)  # the last beat strictly before
    first, last = at_or_after[:, :1], prev[:, -1:]
    second = after.gather(1, first.clamp(max=N - 1))
    second_last = before.gather(1, last.clamp(min=0))
    # each frame's interval: its own; before the first beat the first one; from the last beat on the last one
    lo = torch.where(prev < 0, first, torch.where(after >= N, second_last, prev))
    hi = torch.where(prev < 0, second, torch.where(after >= N, last, after))
    phi = torch.remainder((n - lo).float() / (hi - lo).clamp_min(1).float(), 1.0)
    a = 2 * torch.pi * phi
    out = torch.stack([a.sin(), a.cos(), (2 * a).sin(), (2 * a).cos(), torch.ones_like(a)], -1)
    known = (beats.sum(1) >= 2)[:, None].expand(B, N)
    if ends == "rest":
        known = known & (n >= first) & (n <= last)
    return out * known[..., None].float()


def window_standardise(feats: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """(B, N, 35) features with :data:`WINDOW_COLUMNS` standardised over each window's valid frames
    (``mask`` (B, N) bool; None: all), std floored at :data:`WINDOW_STD_FLOOR`; padded frames keep
    their values (the encoder masks them). The other columns are returned unchanged."""
    x = feats.clone()
    cols = x[..., WINDOW_COLUMNS].float()
    m = torch.ones(cols.shape[:2], dtype=torch.bool, device=x.device) if mask is None else mask.bool()
    w = m[..., None].to(cols.dtype)
    n = w.sum(1, keepdim=True).clamp_min(1.0)
    mean = (cols * w).sum(1, keepdim=True) / n
    std = (((cols - mean) ** 2 * w).sum(1, keepdim=True) / n).sqrt().clamp_min(WINDOW_STD_FLOOR)
    x[..., WINDOW_COLUMNS] = torch.where(m[..., None], (cols - mean) / std, cols).to(x.dtype)
    return x


class MusicEncoder(ConditionEncoder):
    """``Conditions.music_features`` (B, N, 35) and their mask -> ``(tokens (B, N, dim), mask (B, N))``."""

    kind = "music"
    #: token k carries motion frame k: a denoiser with ``frame_cond`` also adds it to motion token k
    frame_aligned = True

    def __init__(self, dim: int, in_dim: int = MUSIC_DIM, window_norm: bool = False, beat_phase: bool = False,
                 phase_ends: str = "carry"):
        super().__init__()
        if phase_ends not in PHASE_ENDS:
            raise ValueError(f"MusicEncoder: phase_ends={phase_ends!r}; valid: {', '.join(PHASE_ENDS)}")
        self.dim = int(dim)
        #: :func:`beat_phase`'s ``ends`` (see the module docstring)
        self.phase_ends = phase_ends
        #: standardise the envelope and the MFCCs over each window (see the module docstring)
        self.window_norm = bool(window_norm)
        self.register_buffer("mean", torch.zeros(in_dim))
        self.register_buffer("std", torch.ones(in_dim))
        # what :meth:`farthest` measures against: the music this encoder last trained on (a fine-tuning's own, which
        # may be real songs, while ``mean`` / ``std`` stay the pretraining's standardisation)
        self.register_buffer("far_mean", torch.zeros(in_dim))
        self.register_buffer("far_std", torch.ones(in_dim))
        self.proj = nn.Linear(in_dim, self.dim)
        #: the beat phase's projection (see the module docstring), zero-initialised; None without ``beat_phase``
        self.phase_proj = nn.Linear(PHASE_DIM, self.dim) if beat_phase else None
        if self.phase_proj is not None:
            nn.init.zeros_(self.phase_proj.weight)
            nn.init.zeros_(self.phase_proj.bias)

    @torch.no_grad()
    def fit(self, features: torch.Tensor) -> None:
        """Standardisation from real feature frames (F, 35); one-hot columns keep a floor of 0.1. It is also
        :meth:`farthest`'s reference until :meth:`fit_reference` sets another."""
        self.fit_reference(features)
        self.mean.copy_(self.far_mean)
        self.std.copy_(self.far_std)

    @torch.no_grad()
    def fit_reference(self, features: torch.Tensor) -> None:
        """:meth:`farthest`'s reference from the feature frames (F, 35) a stage trains on (floor 0.1, as
        :meth:`fit`); the standardisation the projection reads is not touched."""
        x = torch.as_tensor(features, dtype=torch.float32).reshape(-1, self.far_mean.numel())
        self.far_mean.copy_(x.mean(0))
        self.far_std.copy_(x.std(0).clamp_min(0.1))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # checkpoints from before the reference had one: it was the standardisation
        for name, src in (("far_mean", "mean"), ("far_std", "std")):
            if prefix + name not in state_dict and prefix + src in state_dict:
                state_dict[prefix + name] = state_dict[prefix + src].clone()
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @torch.no_grad()
    def farthest(self, features) -> dict[str, float]:
        """The largest standardised distance |x - mean| / std of feature frames (F >= 1, 35) from the music this
        encoder last trained on (:meth:`fit_reference`), per continuous group: ``envelope``, ``mfcc``, ``chroma``
        (the one-hot peaks and beats are not distances). Compare with :data:`FAR_Z`. With ``window_norm`` the
        model never sees the envelope's or the MFCCs' level, so only ``chroma`` is measured."""
        x = torch.as_tensor(features, dtype=torch.float32).reshape(-1, self.far_mean.numel())
        z = ((x - self.far_mean.float().cpu()) / self.far_std.float().cpu()).abs()
        groups = (("chroma", CHROMA),) if self.window_norm else (("envelope", ENVELOPE), ("mfcc", MFCC), ("chroma", CHROMA))
        return {name: float(z[:, sl].max()) for name, sl in groups}

    def blank(self, feats: torch.Tensor, drop: torch.Tensor) -> torch.Tensor:
        """(B, N, 35) features with group g of sample b (:data:`BLANK_GROUPS`) replaced by the encoder's mean
        where ``drop[b, g]`` ((B, len(BLANK_GROUPS)) bool), so that :meth:`standardise` gives 0 there (a
        constant column is centred by the window standardisation too)."""
        if drop.shape != (feats.shape[0], len(BLANK_GROUPS)):
            raise ValueError(f"drop has shape {tuple(drop.shape)}; expected ({feats.shape[0]}, {len(BLANK_GROUPS)})")
        x = feats.clone()
        for g, (_, sl) in enumerate(BLANK_GROUPS):
            rows = drop[:, g].to(x.device)
            if bool(rows.any()):
                x[rows, :, sl] = self.mean[sl].to(x.dtype)
        return x

    def standardise(self, feats: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(B, N, 35) features as the projection sees them: the corpus standardisation, with ``window_norm``
        the window's own for :data:`WINDOW_COLUMNS` (:func:`window_standardise`)."""
        if not self.window_norm:
            return (feats.to(self.proj.weight.dtype) - self.mean) / self.std
        x = (feats.float() - self.mean) / self.std
        x[..., WINDOW_COLUMNS] = window_standardise(feats.float(), mask)[..., WINDOW_COLUMNS]
        return x.to(self.proj.weight.dtype)

    def encode_features(self, feats: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.standardise(feats, mask)
        tok = self.proj(x) + sinusoid(x.shape[1], self.dim, x.device, x.dtype)[None]
        if self.phase_proj is not None:
            tok = tok + self.phase_proj(beat_phase(feats, mask, self.phase_ends).to(x.dtype))
        return tok * mask[..., None].to(tok.dtype), mask

    def forward(self, conditions) -> tuple[torch.Tensor, torch.Tensor]:
        if conditions.music_features is None:
            raise ValueError("MusicEncoder reads Conditions.music_features: set data.music_features=true")
        return self.encode_features(conditions.music_features, conditions.music_features_mask)
