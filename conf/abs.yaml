# python -m sim.abs_baseline: the ABS baseline for the disc (docs/abs.md): ABS-Agile by PPO in
# Table III's MuJoCo scenes, then its reach-avoid network on the policy's rollouts; both exported to
# ONNX under abs.output_dir, which the benchmark's planner ABS and filter abs read
# (python -m sim.benchmark experiment=abs). The default fits 30 minutes on 2 cores.
defaults:
  - paths: default
  - hydra: default
  - _self_
  - experiment: null

task_name: abs
abs:
  output_dir: ${paths.artifacts}/abs
  seed: 0
  scene_seed: 1        # the training's scenes: Table III's distribution under another seed than the benchmark's 0
  envs: 8              # environments in lockstep, each a worker process when workers > 1
  workers: 2
  threads: 1           # torch's threads for the updates, beside the environments' processes
  timesteps: 600000    # PPO decisions (one per scan, 0.1 s of the robot's time)
  timeout: 20.0        # s per training episode
  reward: {progress: 1.0, time: 0.01, collision: 10.0, success: 5.0}
  ppo:
    n_steps: 256       # decisions per environment per update
    batch_size: 512
    n_epochs: 5
    learning_rate: 3.0e-4
    gamma: 0.99
    gae_lambda: 0.95
    ent_coef: 0.0
    net: [128, 128]
  reach_avoid:
    episodes: 800      # rollouts of the trained policy on scenes the PPO run never drew
    explore: 0.5       # the probability that a decision's twist is drawn uniformly instead
    gamma: 0.95        # per decision
    margin_cap: 1.0    # m: clearances beyond it count as safe as 1 m
    iterations: 8      # fitted Q iterations
    epochs: 3          # passes over the data per iteration
    batch_size: 1024
    learning_rate: 1.0e-3
    width: 128
    depth: 2
