"""vf_lightning.logging."""
