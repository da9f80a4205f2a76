"""Pinhole projection through a stored camera matrix, without the simulator.

The camera matrices come from :func:`vf_lightning.envs.cameras.camera_matrix` (which needs
MuJoCo); projecting through them is plain numpy, so data loading and evaluation can use it
where MuJoCo is not installed. Pixel convention: see :mod:`vf_lightning.envs.cameras`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["in_image", "project"]


def project(points: np.ndarray, matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world points through a camera matrix.

    Args:
        points: ``[..., 3]`` world coordinates.
        matrix: ``[3, 4]`` from :func:`~vf_lightning.envs.cameras.camera_matrix`, or
            ``[..., 3, 4]`` broadcast against the points' leading dimensions.

    Returns:
        ``pixels [..., 2]`` as ``(row, col)`` floats and ``depth [...]`` (distance in front of
        the camera along its axis; <= 0 means behind it).
    """
    pts = np.asarray(points, dtype=np.float64)
    mat = np.asarray(matrix, dtype=np.float64)
    hom = np.einsum("...ij,...j->...i", mat[..., :3], pts) + mat[..., 3]
    depth = hom[..., 2]
    safe = np.where(np.abs(depth) < 1e-12, 1e-12, depth)
    return np.stack([hom[..., 1] / safe, hom[..., 0] / safe], axis=-1), depth


def in_image(pixels: np.ndarray, depth: np.ndarray, height: int, width: int) -> np.ndarray:
    """``[...]`` bool: in front of the camera and inside an ``height x width`` image."""
    row, col = pixels[..., 0], pixels[..., 1]
    return (depth > 0) & (row >= -0.5) & (row < height - 0.5) & (col >= -0.5) & (col < width - 0.5)
