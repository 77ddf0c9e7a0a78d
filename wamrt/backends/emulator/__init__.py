"""The emulated WAM: pucks and safety module on a CAN bus, driving a plant (kinematic or MuJoCo)."""

import os

# Without a display MuJoCo's default (GLFW) cannot render offscreen; EGL can. Set before mujoco is imported.
if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")
