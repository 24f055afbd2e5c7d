"""Motion features: the codec, foot contacts, normalisation, resampling."""

from mofusion.motion.features import (  # noqa: F401
    CODEC_VERSION, FeatureSpec, Normalizer, decode, encode, fk_consistency, foot_contacts, integrate_root, resample,
)
