"""Music-to-dance fine-tuning (the music task's stage 3): the pretrained backbone, cross-attending to the
music encoder's frame-aligned tokens (frozen AIST++ features, fixed standardisation, a trainable
projection that keeps training here), fine-tuned with the L1 loss on x0 and the root weight of
:class:`~mofusion.stages.conditional.ConditionalFinetuneModule`, the music dropped with
``task.cond_drop`` for guidance."""

from __future__ import annotations

from mofusion.configs import Music2DanceConfig
from mofusion.nn.encoders import MusicEncoder
from mofusion.stages.checkpoint import register_stage
from mofusion.stages.conditional import ConditionalFinetuneModule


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
        if cfg.frame_cond:  # the backbone gains the zero-initialised frame-aligned music path
            backbone = {**backbone, "model": {**backbone["model"], "frame_cond": True}}
        self.build(backbone, MusicEncoder(int(backbone["model"]["cond_dim"]), window_norm=cfg.window_norm), cfg, adapter, native_meta, optim, seed)
