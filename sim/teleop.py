"""``python -m sim.teleop``: drive the robot from the keyboard in the MuJoCo viewer, through the filter.

For a person at a screen (not run by the tests). Arrow keys: up and down change the speed by
0.25 m/s, left and right the turn rate by 0.5 rad/s; space stops. The filter (``filter=ocr`` by
default, any of ``sim.filters.FILTERS``) overrides the command when the value network says so; the
terminal prints when it does.

    python -m sim.teleop filter=ocr seed=3
"""

from __future__ import annotations

import time

import hydra
import mujoco
import mujoco.viewer
import numpy as np
from omegaconf import DictConfig

from data.geometry import LidarSpec, to_origin_frame
from ocr_vn.spec import ControlBox
from sim.episode import episode_from_config, make_filter
from sim.filters import Observation
from sim.lidar import MujocoLidar
from sim.robot import Tracker
from sim.scene import Scene, SceneSpec

KEY_UP, KEY_DOWN, KEY_LEFT, KEY_RIGHT, KEY_SPACE = 265, 264, 263, 262, 32


@hydra.main(version_base="1.3", config_path="../conf", config_name="episode")
def main(cfg: DictConfig) -> None:
    spec = episode_from_config(cfg)
    value_function = None
    if spec.filter.startswith("ocr"):
        from ocr_vn.runtime import ValueFunction

        value_function = ValueFunction.load(cfg.model)
    scene = Scene.build(
        SceneSpec(
            spec.obstacles, spec.robot_radius, spec.payload, spec.friction, spec.start, walls=spec.walls
        )
    )
    box = ControlBox()
    lidar_spec = LidarSpec()
    lidar, tracker = MujocoLidar(scene, lidar_spec), Tracker(scene, spec.policy, spec.control_period)
    safety = make_filter(spec, value_function, box, lidar_spec)
    command = np.zeros(2)

    def on_key(key: int) -> None:
        step = {KEY_UP: (0.25, 0.0), KEY_DOWN: (-0.25, 0.0), KEY_LEFT: (0.0, 0.5), KEY_RIGHT: (0.0, -0.5)}
        if key == KEY_SPACE:
            command[:] = 0.0
        elif key in step:
            command[:] = np.clip(command + step[key], box.lo, box.hi)

    previous, step_index = None, 0
    with mujoco.viewer.launch_passive(scene.model, scene.data, key_callback=on_key) as viewer:
        while viewer.is_running():
            start = time.perf_counter()
            pose = scene.pose
            if step_index % round(spec.scan_period / spec.control_period) == 0:
                scan, scan_pose = lidar.scan(), pose
            observation = Observation(to_origin_frame(pose, scan_pose), scan, 0.0, pose, pose, previous)
            twist, active = safety(command.copy(), observation)
            if active:
                print(f"filter: {command.round(2)} -> {np.round(twist, 2)}")
            tracker.step(twist)
            previous, step_index = twist, step_index + 1
            viewer.sync()
            if scene.in_collision():
                print("collision")
            time.sleep(max(0.0, spec.control_period - (time.perf_counter() - start)))


if __name__ == "__main__":
    main()
