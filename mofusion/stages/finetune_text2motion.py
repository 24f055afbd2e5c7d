"""Text-to-motion fine-tuning (stage 3 of the text task): the pretrained backbone, cross-attending to a
frozen text encoder's token states, fine-tuned with an L1 loss on x0 and a tunable weight on the root
features (MoFusion's text loss). The body is :class:`~mofusion.stages.conditional.ConditionalFinetuneModule`
(canonical data, or a native skeleton through the skeleton adapter)."""

from __future__ import annotations

from mofusion.configs import Text2MotionConfig, TextConfig
from mofusion.nn.encoders import TextEncoder
from mofusion.stages.checkpoint import register_stage
from mofusion.stages.conditional import ConditionalFinetuneModule


@register_stage("finetune_text2motion")
class Text2MotionFinetuneModule(ConditionalFinetuneModule):
    """``backbone``: the pretraining hyperparameters (model, diffusion, optim, data_meta); ``text``: the
    encoder (:class:`TextConfig`); ``task``: :class:`Text2MotionConfig`; ``native_meta``: the data's meta."""

    condition_kind = "text"

    def __init__(self, backbone: dict, text: dict, task: dict, adapter: dict, native_meta: dict, optim: dict,
                 seed: int = 0, total_steps: int = 1000, run_config: dict | None = None):
        super().__init__()
        self.save_hyperparameters()
        tcfg = TextConfig(**{**text, "enabled": True})
        self.build(backbone, TextEncoder(tcfg.path, tcfg.max_length), Text2MotionConfig(**task), adapter,
                   native_meta, optim, seed)

    def extra_metadata(self) -> dict:
        return {"text_encoder": self.encoder.identity}
