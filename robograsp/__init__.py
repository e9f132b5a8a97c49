"""RoboGrasp: grasp-conditioned robot policies, the MuJoCo twin, datasets and evaluation.

MuJoCo picks its OpenGL backend when it is first imported, so the default is set here,
before any submodule imports it: with no display, render offscreen through EGL (Mesa on
headless machines). Set MUJOCO_GL yourself (egl, osmesa, glfw) to override.
"""

import os as _os

if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"
