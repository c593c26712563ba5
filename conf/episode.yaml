# python -m sim.apps.episode (and sim.apps.teleop): one MuJoCo episode with a planner, a low-level policy and a filter.
defaults:
  - paths: default
  - filter: default   # the QP's objective and speed limit
  - hydra: default
  - _self_
  - experiment: null

task_name: episode
onnx: ${paths.export}/ocr_vn.onnx   # the exported filter (read by the ocr modes)
abs_dir: ${paths.artifacts}/abs     # the trained ABS baseline (read by planner ABS and filter abs; python -m sim.abs_baseline)
output_dir: ${paths.artifacts}/sim/episode
video:
  enabled: false      # an MP4 with LiDAR, trail and a value panel (sim.viz.video; needs OpenGL, e.g. MUJOCO_GL=egl)
  camera: follow      # follow (the robot) | arena (the whole arena)
log: false            # an MCAP log for Foxglove (sim.viz.log; pip install -e '.[log]')
bag: false            # a ROS 2 bag in standard types, for ros2 bag play (sim.viz.bag; pip install -e '.[bag]')
seed: 0               # draws the obstacles and seeds the planner
obstacles: null       # [[cx, cy, r], ...] in m; null: 4 drawn from the seed (docs/benchmark.md)
payload: 0.0          # kg
friction: 1.0
planner: PS           # PS | NVE | HMN | ABS (sim.planners.PLANNERS)
policy: agile         # agile | smooth | go1 (sim.robots.POLICIES)
filter:
  name: ocr           # none | ocr | ocr_no_de | ocr_no_cal | oracle | oracle_fixed | cbf | ocr_speed_bound | ocr_speed_scan | abs
  delta: null         # m: overrides the calibrated level of ocr and ocr_no_de; null: calibrated
                      # objective and speed_limit: conf/filter/default.yaml
timeout: 60.0         # s
pose_noise: [0.0, 0.0, 0.0]
walls: null          # half-size (m) of a walled square arena; null: open floor
scene:                # a benchmark scene instead (sim.benchmark.conditions): its obstacles, payload, friction and movers
  family: null        # table_iii | moving; null: the settings above
  variant: people     # the family's variant (table_iii: easy | medium | hard; moving: people | boxdrop)
  trial: 0            # the scene's index
