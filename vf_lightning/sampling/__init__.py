"""vf_lightning.sampling."""
