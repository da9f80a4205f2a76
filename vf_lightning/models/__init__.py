"""vf_lightning.models."""
