"""``python -m sim.apps.teleop``: drive the robot from the keyboard in the MuJoCo viewer, through the filter.

For a person at a screen (not run by the tests). Arrow keys: up and down change the speed by
0.25 m/s, left and right the turn rate by 0.5 rad/s; space stops. The filter (``filter.name=ocr``
by default, any of ``sim.filters.FILTERS``) overrides the command when it must; the terminal
prints when it does. Each control period is one ``sim.episode.Episode.step`` with the keyboard's
command as the nominal twist: the benchmark's step, with the loaded model's LiDAR and control
box and the scan's real age.

    python -m sim.apps.teleop filter.name=ocr seed=3
"""

from __future__ import annotations

import time

import hydra
import mujoco.viewer
import numpy as np
from omegaconf import DictConfig

from sim.apps.episode import episode_from_config, load_model
from sim.episode import Episode

KEY_UP, KEY_DOWN, KEY_LEFT, KEY_RIGHT, KEY_SPACE = 265, 264, 263, 262, 32


@hydra.main(version_base="1.3", config_path="../../conf", config_name="episode")
def main(cfg: DictConfig) -> None:
    spec = episode_from_config(cfg)
    episode = Episode(spec, load_model(cfg, spec))
    box = episode.deployment.control
    command = np.zeros(2)

    def on_key(key: int) -> None:
        step = {KEY_UP: (0.25, 0.0), KEY_DOWN: (-0.25, 0.0), KEY_LEFT: (0.0, 0.5), KEY_RIGHT: (0.0, -0.5)}
        if key == KEY_SPACE:
            command[:] = 0.0
        elif key in step:
            command[:] = np.clip(command + step[key], box.lo, box.hi)

    with mujoco.viewer.launch_passive(episode.scene.model, episode.scene.data, key_callback=on_key) as viewer:
        while viewer.is_running():
            start = time.perf_counter()
            step = episode.step(command.copy())
            if step.active:
                print(f"filter: {step.nominal.round(2)} -> {step.applied.round(2)}")
            if step.outcome is not None:
                print(step.outcome)
            viewer.sync()
            time.sleep(max(0.0, spec.control_period - (time.perf_counter() - start)))


if __name__ == "__main__":
    main()
