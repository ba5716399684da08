"""MuJoCo twin of the two-UR12e cell: scene composition, tasks, physics, clouds, rendering."""

import os

# headless rendering by default (a user with a display may set MUJOCO_GL=glfw)
os.environ.setdefault("MUJOCO_GL", "egl")
