"""vf_lightning.data."""
