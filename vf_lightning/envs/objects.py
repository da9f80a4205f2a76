"""Scene objects: L-shaped blocks, distractor cylinders and the flexcomp cloth.

The model is compiled once per environment with a fixed number of object bodies; each episode
draws new block shapes and colours and writes them into the compiled model (sizes, offsets,
colours, mass and inertia, and the collision bounds MuJoCo derives from sizes at compile time),
so a reset costs microseconds instead of a recompile and a new GL context.

An L-block is two boxes of height ``height`` in one rigid body: the *long arm*
(``long_length x width``) along the body's x axis, and the *short arm* (``width x
short_length``) standing at the long arm's +x end towards +y. The body origin is the centre of
the long arm's free part (the part the short arm does not touch), at mid-height: the block's
**reference point**. It is always inside the block, a two-finger gripper closing across the
long arm there never touches the short arm, and it is what ground truth projects into the
images and what task goals move.

Splits: ``train`` and ``heldout`` use disjoint ranges of long-arm length and width and disjoint
colour regions, so a model trained on ``train`` data never saw a ``heldout`` block.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

__all__ = [
    "CLOTH_NAME",
    "TWO_TONE_SHADE",
    "Distractor",
    "LBlock",
    "SceneParams",
    "in_heldout_colour_region",
    "lblock_boxes",
    "lblock_inertia",
    "lblock_footprint_gap",
    "lblock_outline_distance",
    "sample_distractor",
    "sample_lblock",
]

CLOTH_NAME = "cloth"

#: Brightness of a two-tone block's short arm relative to its colour.
TWO_TONE_SHADE = 0.6

#: (low, high) ranges per split, metres.
_LONG = {"train": (0.06, 0.09), "heldout": (0.095, 0.11)}
_SHORT = {"train": (0.03, 0.06), "heldout": (0.03, 0.06)}
_WIDTH = {"train": (0.025, 0.033), "heldout": (0.035, 0.040)}
_HEIGHT = (0.03, 0.045)


def in_heldout_colour_region(rgb: np.ndarray) -> bool:
    """The held-out colours: a cyan-green corner of the U(0.3, 1)^3 cube (~8% of it)."""
    r, g, _ = rgb
    return bool(r < 0.5 and g > 0.8)


@dataclass
class LBlock:
    """One L-shaped block (metres; ``rgba`` in [0, 1])."""

    long_length: float
    short_length: float
    width: float
    height: float
    rgba: np.ndarray

    @property
    def radius(self) -> float:
        """Bounding radius in the table plane around the reference point."""
        ext_x = self.long_length / 2 + self.width / 2
        ext_y = self.width / 2 + self.short_length
        return float(np.hypot(ext_x, ext_y))


@dataclass
class Distractor:
    """A cylinder that no task refers to."""

    radius: float
    height: float
    rgba: np.ndarray


@dataclass
class SceneParams:
    """Per-episode shapes and colours (what the compiled model is overwritten with)."""

    blocks: list[LBlock] = field(default_factory=list)
    distractors: list[Distractor] = field(default_factory=list)


def _colour(rng: np.random.RandomState, split: str) -> np.ndarray:
    # Colours U(0.3, 1)^3 (orig), split by region; rejection sampling keeps each split uniform.
    for _ in range(1000):
        rgb = rng.uniform(0.3, 1.0, size=3)
        if in_heldout_colour_region(rgb) == (split == "heldout"):
            return np.concatenate([rgb, [1.0]])
    raise RuntimeError("colour rejection sampling failed")  # pragma: no cover


def sample_lblock(rng: np.random.RandomState, split: str, scale: float = 1.0) -> LBlock:
    """Draw an L-block of a split (see module docstring); ``scale`` multiplies its arm lengths
    and width (the same random draws, so a seed gives the same block at every scale)."""
    return LBlock(
        long_length=scale * float(rng.uniform(*_LONG[split])),
        short_length=scale * float(rng.uniform(*_SHORT[split])),
        width=scale * float(rng.uniform(*_WIDTH[split])),
        height=float(rng.uniform(*_HEIGHT)),
        rgba=_colour(rng, split),
    )


def sample_distractor(rng: np.random.RandomState) -> Distractor:
    """A distractor cylinder; grey-ish or any colour, never constrained by the split."""
    return Distractor(
        radius=float(rng.uniform(0.015, 0.025)),
        height=float(rng.uniform(0.03, 0.06)),
        rgba=np.concatenate([rng.uniform(0.2, 1.0, size=3), [1.0]]),
    )


def lblock_boxes(block: LBlock) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Half-sizes and body-frame centres of the two boxes: ``(size_a, pos_a, size_b, pos_b)``."""
    h2 = block.height / 2
    w = block.width
    size_a = np.array([block.long_length / 2, w / 2, h2])
    pos_a = np.array([w / 2, 0.0, 0.0])  # free part [-l/2, l/2 - w] centred on the origin
    size_b = np.array([w / 2, block.short_length / 2, h2])
    pos_b = np.array([block.long_length / 2, w / 2 + block.short_length / 2, 0.0])
    return size_a, pos_a, size_b, pos_b


def lblock_outline_distance(block: LBlock, centre: np.ndarray, yaw: float, point: np.ndarray) -> float:
    """Distance (m) in the table plane from ``point [2]`` to the block's footprint (0 inside).

    ``centre [2]`` is the block's reference point and ``yaw`` its rotation about z.
    """
    c, s = np.cos(yaw), np.sin(yaw)
    d = np.asarray(point, dtype=float) - np.asarray(centre, dtype=float)
    local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])  # R(-yaw) d
    size_a, pos_a, size_b, pos_b = lblock_boxes(block)
    out = []
    for size, pos in ((size_a, pos_a), (size_b, pos_b)):
        excess = np.maximum(np.abs(local - pos[:2]) - size[:2], 0.0)
        out.append(float(np.linalg.norm(excess)))
    return min(out)


def _box_corners(block: LBlock, centre: np.ndarray, yaw: float) -> list[np.ndarray]:
    """World ``[4, 2]`` corners (in order around the box) of the block's two boxes."""
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s], [s, c]])
    size_a, pos_a, size_b, pos_b = lblock_boxes(block)
    signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    return [
        (pos[:2] + signs * size[:2]) @ rot.T + np.asarray(centre, dtype=float)
        for size, pos in ((size_a, pos_a), (size_b, pos_b))
    ]


def _separated(p: np.ndarray, q: np.ndarray) -> bool:
    """Separating-axis test of two convex polygons ``[n, 2]`` (corners in order)."""
    for poly in (p, q):
        for k in range(len(poly)):
            edge = poly[(k + 1) % len(poly)] - poly[k]
            axis = np.array([-edge[1], edge[0]])
            pp, qq = p @ axis, q @ axis
            if pp.max() < qq.min() or qq.max() < pp.min():
                return True
    return False


def _point_to_polygon_edges(x: np.ndarray, poly: np.ndarray) -> float:
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", x - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - x, axis=1)))


def _convex_gap(p: np.ndarray, q: np.ndarray) -> float:
    """Distance between two convex polygons ``[n, 2]`` (corners in order); 0 if they overlap."""
    if not _separated(p, q):
        return 0.0
    # of two separated convex polygons, the closest pair of points includes a corner
    return min(
        min(_point_to_polygon_edges(x, q) for x in p),
        min(_point_to_polygon_edges(x, p) for x in q),
    )


def lblock_footprint_gap(
    block_a: LBlock, centre_a: np.ndarray, yaw_a: float, block_b: LBlock, centre_b: np.ndarray, yaw_b: float
) -> float:
    """Distance (m) in the table plane between two blocks' footprints; 0 when they intersect.

    ``centre_*`` are the blocks' reference points ``[2]`` and ``yaw_*`` their rotations about z.
    """
    return min(
        _convex_gap(p, q)
        for p in _box_corners(block_a, centre_a, yaw_a)
        for q in _box_corners(block_b, centre_b, yaw_b)
    )


def lblock_inertia(
    block: LBlock, density: float
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Mass, centre of mass, principal inertia and its frame quaternion (wxyz) of an L-block."""
    size_a, pos_a, size_b, pos_b = lblock_boxes(block)
    masses, centres, tensors = [], [], []
    for size, pos in ((size_a, pos_a), (size_b, pos_b)):
        dims = 2 * size
        m = density * float(np.prod(dims))
        masses.append(m)
        centres.append(pos)
        tensors.append(
            np.diag(
                [
                    m * (dims[1] ** 2 + dims[2] ** 2) / 12,
                    m * (dims[0] ** 2 + dims[2] ** 2) / 12,
                    m * (dims[0] ** 2 + dims[1] ** 2) / 12,
                ]
            )
        )
    mass = sum(masses)
    com = sum(m * c for m, c in zip(masses, centres)) / mass
    inertia = np.zeros((3, 3))
    for m, c, t in zip(masses, centres, tensors):
        r = c - com
        inertia += t + m * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
    values, vectors = np.linalg.eigh(inertia)
    if np.linalg.det(vectors) < 0:
        vectors[:, 0] *= -1
    quat = _mat_to_quat(vectors)
    return float(mass), com, values, quat


def _mat_to_quat(mat: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(mat, dtype=np.float64).reshape(9))
    return q
