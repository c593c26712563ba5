"""MuJoCo deployment harness: scenes, a robot with unmodelled dynamics, LiDAR, planners, episodes."""

import os

# off-screen rendering (videos) on machines without a display; set MUJOCO_GL to choose another
os.environ.setdefault("MUJOCO_GL", "egl")
