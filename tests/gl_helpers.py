"""Whether an OpenGL backend loads, probed with bare mujoco (shared by the rendering tests)."""

from __future__ import annotations

import os

import pytest


def gl_unavailable() -> str | None:
    """Why no OpenGL backend loads, or ``None``: probed with bare mujoco only, so that an error
    of the project's own rendering code fails the tests instead of skipping them."""
    from vf_lightning.envs.cameras import prepare_gl

    prepare_gl()  # before the first GL context (see its docstring); not part of the probe
    try:
        import mujoco

        model = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
        renderer = mujoco.Renderer(model, 8, 8)
        renderer.close()
    except Exception as exc:  # noqa: BLE001 - any GL failure of bare mujoco means "skip", with its reason
        return f"no OpenGL backend loads (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {type(exc).__name__}: {exc}"
    return None


NO_GL = gl_unavailable()
#: skip a test, with the reason, where no OpenGL backend loads
needs_gl = pytest.mark.skipif(NO_GL is not None, reason=NO_GL or "")
