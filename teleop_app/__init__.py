"""The RoboGrasp teleoperation and data-collection app (`teleop-app`)."""

import robograsp as _robograsp  # noqa: F401  (sets the offscreen MuJoCo GL default first)
