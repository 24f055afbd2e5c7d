"""Music-to-dance fine-tuning (the music task's stage 3): the pretrained backbone, cross-attending to the
music encoder's frame-aligned tokens (frozen AIST++ features, fixed standardisation, a trainable
projection that keeps training here), fine-tuned with the L1 loss on x0 and the root weight of
:class:`~mofusion.stages.conditional.ConditionalFinetuneModule`, the music dropped with
``task.cond_drop`` for guidance, and with ``task.group_drop`` some training windows' feature groups
blanked (:meth:`~mofusion.nn.encoders.MusicEncoder.blank`). With ``task.beat_phase`` the encoder gains the
beat phase's zero-initialised projection, which the pretraining lacks: the hand-off adds it at zero and it
trains from there. With ``task.beat_loss`` the loss gains beat refinement's slope hinge on the x0 prediction
(:meth:`Music2DanceFinetuneModule.auxiliary_losses`), like the geometric losses MDM and EDGE add to theirs."""

from __future__ import annotations

from dataclasses import replace

import torch

from mofusion.configs import Music2DanceConfig
from mofusion.data.batch import MotionBatch
from mofusion.errors import ConfigError
from mofusion.formats.music import BEATS
from mofusion.nn.encoders import MusicEncoder
from mofusion.nn.encoders.music import BLANK_GROUPS, PHASE_ENDS
from mofusion.stages.checkpoint import register_stage
from mofusion.stages.conditional import ConditionalFinetuneModule
from mofusion.tasks.beats import BeatRefineConfig, beat_hinge


@register_stage("finetune_music2dance")
class Music2DanceFinetuneModule(ConditionalFinetuneModule):
    """``backbone``: the pretraining hyperparameters (model, diffusion, optim, data_meta); ``task``:
    :class:`Music2DanceConfig`; ``native_meta``: the data's meta. The music encoder's width is the
    backbone's ``cond_dim``; its weights and statistics come from the pretraining (the hand-off)."""

    condition_kind = "music"

    def __init__(self, backbone: dict, task: dict, adapter: dict, native_meta: dict, optim: dict,
                 seed: int = 0, total_steps: int = 1000, run_config: dict | None = None):
        super().__init__()
        self.save_hyperparameters()
        cfg = Music2DanceConfig(**task)
        if not 0.0 <= float(cfg.group_drop) < 1.0:
            raise ConfigError(f"music2dance.group_drop={cfg.group_drop}: a probability in [0, 1)")
        if not (float(cfg.beat_loss) >= 0.0 and float(cfg.beat_margin) >= 0.0):
            raise ConfigError(f"music2dance.beat_loss={cfg.beat_loss}, music2dance.beat_margin={cfg.beat_margin}: "
                              "both >= 0")
        self.beat_cfg = BeatRefineConfig(margin=float(cfg.beat_margin))
        self._beat_skeleton = None  # built once from the meta on the term's first step, not every step
        if cfg.frame_cond:  # the backbone gains the zero-initialised frame-aligned music path
            backbone = {**backbone, "model": {**backbone["model"], "frame_cond": True}}
        if cfg.beat_phase_ends not in PHASE_ENDS:
            raise ConfigError(f"music2dance.beat_phase_ends={cfg.beat_phase_ends!r}: give one of "
                              f"{', '.join(PHASE_ENDS)}")
        encoder = MusicEncoder(int(backbone["model"]["cond_dim"]), window_norm=cfg.window_norm,
                               beat_phase=cfg.beat_phase, phase_ends=cfg.beat_phase_ends)
        self.build(backbone, encoder, cfg, adapter, native_meta, optim, seed)

    def augment(self, batch: MotionBatch, g: torch.Generator) -> MotionBatch:
        """With ``group_drop``, each window's envelope, MFCCs, chroma and peaks blanked independently with
        that probability (drawn from the step's generator ``g``); the beat column is kept."""
        feats = batch.conditions.music_features
        p = float(self.task.group_drop)
        if p <= 0 or feats is None:
            return batch
        drop = torch.rand(feats.shape[0], len(BLANK_GROUPS), generator=g, device=feats.device) < p
        self.log("train/music_groups_kept", 1.0 - drop.float().mean(), batch_size=batch.batch_size)
        return replace(batch, conditions=replace(batch.conditions, music_features=self.encoder.blank(feats, drop)))

    def auxiliary_losses(self, batch: MotionBatch, pred: torch.Tensor, t: torch.Tensor,
                         keep: torch.Tensor) -> dict[str, torch.Tensor]:
        """With ``beat_loss``: ``beat_hinge``, the mean over the windows whose music is kept (``keep``) of
        :func:`~mofusion.tasks.beats.beat_hinge` on the denormalised prediction against the window's own beat
        column (a dropped song gives the model no beats to follow, so it is not asked to)."""
        feats = batch.conditions.music_features
        if float(self.task.beat_loss) <= 0.0 or feats is None:
            return {}
        x = self.denormalize_prediction(pred)
        if self._beat_skeleton is None:
            self._beat_skeleton = self.skeleton
        h = beat_hinge(x, self._beat_skeleton, float(batch.fps), feats[..., BEATS] > 0.5, batch.mask, self.beat_cfg,
                       root_relative=True)
        w = keep.to(h.dtype)
        return {"beat_hinge": (h * w).sum() / w.sum().clamp_min(1.0)}

    def auxiliary_weight(self, name: str) -> float:
        if name != "beat_hinge":
            raise KeyError(name)
        return float(self.task.beat_loss)
