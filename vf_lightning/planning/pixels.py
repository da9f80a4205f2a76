"""Designated pixels <-> pixel distributions, for the planners.

The functions live in :mod:`vf_lightning.models.pixels` (the predictor's training loss uses
them too, and ``models/`` never imports ``planning/``); this module keeps the planning-side
import path.
"""

from __future__ import annotations

from vf_lightning.models.pixels import distribution_mean, points_to_distributions

__all__ = ["distribution_mean", "points_to_distributions"]
