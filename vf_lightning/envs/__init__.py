"""vf_lightning.envs."""
