"""Choose the headless OpenGL back end before MuJoCo is imported (MuJoCo reads ``MUJOCO_GL`` once, at import).

``MUJOCO_GL`` set by the user wins. Otherwise EGL (Mesa's software rasterizer on a machine
without GPU, the GPU driver where there is one) when an EGL display initializes, else
OSMesa. The probe runs in a child process, so that MuJoCo is not imported here with the wrong choice.
"""

from __future__ import annotations

import os
import subprocess
import sys


def _egl_works() -> bool:
    """True when MuJoCo's EGL context opens (probed in a child process: a failed EGL import cannot be undone)."""
    code = "from mujoco.egl import GLContext; GLContext(8, 8).free()"
    env = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    try:
        return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, timeout=60).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def select_gl_backend() -> str:
    """Set ``MUJOCO_GL`` (and PyOpenGL's platform) if unset; return the back end in use."""
    if "MUJOCO_GL" not in os.environ and "mujoco" not in sys.modules:
        os.environ["MUJOCO_GL"] = "egl" if _egl_works() else "osmesa"
    backend = os.environ.get("MUJOCO_GL", "glfw")
    if backend in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    return backend


GL_BACKEND = select_gl_backend()
