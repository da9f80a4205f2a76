"""vf_lightning.evaluation."""
