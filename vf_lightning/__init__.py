"""vf_lightning: Visual Foresight (Ebert, Finn et al. 2018) in PyTorch Lightning."""

import os

# The one module-level side effect of the package: headless MuJoCo rendering. It must happen
# before dm_control or mujoco is imported anywhere, so it lives at the package root.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
