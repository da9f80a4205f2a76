"""Shared pytest setup: no network for trackers, headless rendering."""

import os

os.environ.setdefault("WANDB_MODE", "disabled")
os.environ.setdefault("MUJOCO_GL", "egl")
