"""tapjax: TAP (Target value As Potential) reward shaping for JAX/MJX off-policy RL."""

import os

# Headless MuJoCo rendering (``tapjax eval --video``): MuJoCo picks its GL backend when it is
# first imported, and its default (GLFW) needs a display.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
  os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"
