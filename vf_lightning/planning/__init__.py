"""vf_lightning.planning."""
