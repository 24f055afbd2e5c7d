"""Training stages, one LightningModule each; shared steps are plain functions in ``common``."""
