"""Cameras of the tabletop: placement, pinhole camera matrices, projection, lean rendering.

Pixel convention (used everywhere in vf_lightning): ``(row, col)`` floats with the origin at
the top-left of the image and pixel *centres* at integer coordinates, so ``round(row)``,
``round(col)`` index the pixel that contains a projected point. Images are ``[H, W, 3]`` uint8
with row 0 at the top (what ``mujoco.Renderer`` returns).

The projection model is the standard pinhole one of MuJoCo's OpenGL renderer: a camera looks
along its local ``-z`` axis with ``+x`` to the right and ``+y`` up, vertical field of view
``fovy``, focal length in pixels ``f = (H / 2) / tan(fovy / 2)``::

    p_cam = R^T (p - c)
    col = W / 2 + f * x_cam / (-z_cam) - 1/2
    row = H / 2 - f * y_cam / (-z_cam) - 1/2

:func:`camera_matrix` packs this into a ``[3, 4]`` matrix ``P`` with
``(col * w, row * w, w) = P @ (x, y, z, 1)``.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Sequence

import mujoco
import numpy as np

from vf_lightning.envs.config import CAMERAS, CameraPlacement
from vf_lightning.envs.projection import in_image, project

__all__ = [
    "CAMERAS",
    "CameraPlacement",
    "MultiCameraRenderer",
    "camera_matrix",
    "camera_xml",
    "deproject_to_plane",
    "plane_point_fit",
    "plane_rotation_homography",
    "in_image",
    "prepare_gl",
    "project",
    "triangulate",
    "visible",
]


def camera_xml(name: str, placement: CameraPlacement | None = None) -> str:
    """The ``<camera>`` element of a named camera, at ``placement`` (default: :data:`CAMERAS`)."""
    c = CAMERAS[name] if placement is None else placement
    pos = " ".join(f"{v:.6g}" for v in c.position)
    axes = " ".join(f"{v:.6g}" for v in c.xyaxes())
    return f'<camera name="{name}" pos="{pos}" xyaxes="{axes}" fovy="{c.fovy:g}"/>'


def camera_matrix(
    model: mujoco.MjModel, data: mujoco.MjData, camera: int | str, height: int, width: int
) -> np.ndarray:
    """``[3, 4]`` pinhole matrix of a camera for an ``height x width`` image (module docstring).

    Uses the camera's current world pose (``data.cam_xpos``, ``data.cam_xmat``), so call it
    after ``mj_forward`` / a step.
    """
    cam_id = camera if isinstance(camera, int) else model.camera(camera).id
    pos = data.cam_xpos[cam_id]
    rot = data.cam_xmat[cam_id].reshape(3, 3)  # columns: camera axes in world coordinates
    f = 0.5 * height / np.tan(np.deg2rad(model.cam_fovy[cam_id]) / 2.0)
    # Camera frame -> (col*w, row*w, w) with w = -z_cam (distance in front of the camera).
    intrinsic = np.array(
        [
            [f, 0.0, -(width / 2.0 - 0.5)],
            [0.0, -f, -(height / 2.0 - 0.5)],
            [0.0, 0.0, -1.0],
        ]
    )
    extrinsic = np.concatenate([rot.T, (-rot.T @ pos)[:, None]], axis=1)
    return intrinsic @ extrinsic


def deproject_to_plane(pixel: np.ndarray, matrix: np.ndarray, z: float) -> np.ndarray:
    """World point ``[3]`` on the horizontal plane at height ``z`` that projects to ``pixel``.

    The calibrated-camera inverse of :func:`project` (``pixel`` = ``(row, col)``).
    """
    row, col = float(pixel[0]), float(pixel[1])
    # (P0 - col P2) . X = 0 and (P1 - row P2) . X = 0 with X = (x, y, z, 1): linear in x, y.
    a = np.stack([matrix[0] - col * matrix[2], matrix[1] - row * matrix[2]])
    lhs = a[:, :2]
    rhs = -(a[:, 2] * z + a[:, 3])
    xy = np.linalg.solve(lhs, rhs)
    return np.array([xy[0], xy[1], z])


def plane_point_fit(
    pixels: np.ndarray, matrices: np.ndarray, z: float, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The world point on the horizontal plane at height ``z`` that best explains ``pixels [V, 2]``
    seen by ``matrices [V, 3, 4]`` (linear least squares on the projection equations, as
    :func:`deproject_to_plane` for one view), and each view's reprojection error (px, ``[V]``).

    ``weights [V]`` (non-negative, not all 0; ``None``: equal) weigh each view's two equations,
    so a view trusted more pulls the point toward its own pixel. With two or more views the
    errors say how well the views agree on one point of the plane: near zero when every pixel
    shows the same point at that height.
    """
    if weights is None:
        weights = np.ones(len(matrices))
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != (len(matrices),) or not np.isfinite(weights).all() or (weights < 0).any() or weights.sum() <= 0:
        raise ValueError(f"weights must be [V={len(matrices)}] finite, >= 0 and not all 0; got {weights.tolist()}")
    rows, rhs = [], []
    for (row, col), p, w in zip(np.asarray(pixels, dtype=np.float64), matrices, np.sqrt(weights)):
        for a in (p[0] - col * p[2], p[1] - row * p[2]):
            rows.append(w * a[:2])
            rhs.append(-w * (a[2] * z + a[3]))
    xy, *_ = np.linalg.lstsq(np.asarray(rows), np.asarray(rhs), rcond=None)
    point = np.array([xy[0], xy[1], z])
    seen = np.array([project(point, m)[0] for m in matrices])  # [V, 2] (row, col)
    return point, np.linalg.norm(seen - np.asarray(pixels, dtype=np.float64), axis=-1)


def plane_rotation_homography(matrix: np.ndarray, centre: np.ndarray, degrees: float) -> np.ndarray:
    """``[3, 3]`` image homography, acting on ``(row, col, 1)``, of turning the horizontal plane
    through ``centre`` (world ``[3]``) by ``degrees`` about the vertical axis through ``centre``
    (counter-clockwise seen from above, the sign of an object's yaw), seen by the camera
    ``matrix [3, 4]``.

    Exact for points on that plane (a block's top face when ``centre`` is on it), approximate
    off it. ``H @ (row, col, 1)`` of a pixel before the turn is, up to scale, the pixel after.
    """
    z = float(centre[2])
    # plane (x, y, 1) -> (row w, col w, w): the projection's first two rows swapped
    plane = np.stack([matrix[:, 0], matrix[:, 1], matrix[:, 2] * z + matrix[:, 3]], axis=1)[[1, 0, 2]]
    c, s = np.cos(np.deg2rad(degrees)), np.sin(np.deg2rad(degrees))
    cx, cy = float(centre[0]), float(centre[1])
    turn = np.array([[c, -s, cx - c * cx + s * cy], [s, c, cy - s * cx - c * cy], [0.0, 0.0, 1.0]])
    return plane @ turn @ np.linalg.inv(plane)


def triangulate(pixels: np.ndarray, matrices: np.ndarray) -> np.ndarray:
    """World point ``[3]`` seen at ``pixels [V, 2]`` by cameras ``matrices [V, 3, 4]`` (V >= 2).

    Linear least squares (DLT) on the projection equations.
    """
    rows = []
    for (row, col), p in zip(np.asarray(pixels, dtype=np.float64), matrices):
        rows.append(p[0] - col * p[2])
        rows.append(p[1] - row * p[2])
    a = np.asarray(rows)
    sol, *_ = np.linalg.lstsq(a[:, :3], -a[:, 3], rcond=None)
    return sol


def visible(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    camera: int,
    points: np.ndarray,
    pixels: np.ndarray,
    depth: np.ndarray,
    owner_bodies: Sequence[int],
    height: int,
    width: int,
    tolerance: float = 2e-3,
) -> np.ndarray:
    """Whether each point is seen by a camera: in frame, in front of it and not occluded.

    A point is occluded when the ray from the camera towards it first hits a geom of another
    body more than ``tolerance`` metres before the point (a point inside its own object, like a
    block's reference point, is reached through that object's surface and stays visible).

    Args:
        camera: camera id.
        points: ``[N, 3]`` world points.
        pixels: ``[N, 2]`` their projections, ``depth``: ``[N]``.
        owner_bodies: ``[N]`` body id owning each point (``-1``: none).

    Returns:
        ``[N]`` bool.
    """
    out = np.zeros(len(points), dtype=bool)
    cam_pos = data.cam_xpos[camera].copy()
    geomid = np.zeros(1, dtype=np.int32)
    for i, (p, px, d) in enumerate(zip(points, pixels, depth)):
        if d <= 0 or not (-0.5 <= px[0] < height - 0.5 and -0.5 <= px[1] < width - 0.5):
            continue
        vec = np.asarray(p, dtype=np.float64) - cam_pos
        dist = float(np.linalg.norm(vec))
        frac = mujoco.mj_ray(model, data, cam_pos, vec / dist, None, 1, -1, geomid)
        if frac < 0 or frac >= dist - tolerance:
            out[i] = True
            continue
        hit_body = int(model.geom_bodyid[geomid[0]]) if geomid[0] >= 0 else -1
        out[i] = hit_body >= 0 and hit_body == owner_bodies[i]
    return out


def prepare_gl() -> None:
    """Call before dm_control is imported / the first GL context exists (envs/__init__ does).

    With Mesa's software EGL (llvmpipe, the CPU machines' backend) a process that has opened
    an EGL display (``import dm_control.mujoco`` does, as does creating a renderer) segfaults
    when it later loads triton's LLVM (``import lightning`` or ``torch._dynamo`` do). Loading
    triton first is safe, so this imports its native library when triton is installed and not
    loaded yet (about a second, once per process). On GPU EGL drivers it is harmless.
    """
    if "triton._C.libtriton" in sys.modules:
        return
    try:
        if importlib.util.find_spec("triton") is None:
            return
    except (ImportError, ValueError):
        return
    try:
        importlib.import_module("triton._C.libtriton")
    except ImportError:  # a broken triton install: nothing to protect against
        pass


class MultiCameraRenderer:
    """Renders several fixed cameras of one model into a preallocated ``[V, H, W, 3]`` buffer.

    One ``mujoco.Renderer`` (one GL context) serves all cameras. It is created lazily on the
    first render, so an environment can be built in a parent process and used after a fork.
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int, cameras: Sequence[str]):
        self._model = model
        self.height, self.width = int(height), int(width)
        self.camera_ids = [model.camera(name).id for name in cameras]
        self._renderer: mujoco.Renderer | None = None

    def _ensure(self) -> mujoco.Renderer:
        if self._renderer is None:
            prepare_gl()
            self._renderer = mujoco.Renderer(self._model, self.height, self.width)
        return self._renderer

    def render(self, data: mujoco.MjData, out: np.ndarray | None = None) -> np.ndarray:
        """``[V, H, W, 3]`` uint8 images of the current state (no physics is stepped)."""
        renderer = self._ensure()
        if out is None:
            out = np.empty((len(self.camera_ids), self.height, self.width, 3), dtype=np.uint8)
        for v, cam in enumerate(self.camera_ids):
            renderer.update_scene(data, camera=cam)
            renderer.render(out=out[v])
        return out

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __del__(self):  # pragma: no cover - best effort at interpreter shutdown
        try:
            self.close()
        except Exception:  # noqa: BLE001 - GL teardown order at exit is not ours to fix
            pass
