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
  envs: 8              # environments stepped together
  subprocesses: true   # each environment in a worker process of its own (SB3's SubprocVecEnv); false: all in this one
  threads: 1           # torch's threads for the updates, beside the environments' processes
  timesteps: 600000    # PPO decisions (one per scan, 0.1 s of the robot's time)
  timeout: 20.0        # s per training episode
  reward:              # per decision (sim.abs_baseline.env.Reward)
    progress: 1.0      # per m the goal came nearer
    time: 0.01         # the cost of each decision
    collision: 10.0    # at a contact (it ends the episode)
    success: 5.0       # within the goal radius (it ends the episode)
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
    episodes: 4000     # rollouts of the trained policy on scenes the PPO run never drew
    start: 0.2         # the probability that a decision outside a hold and its cooldown starts one
    hold: 5            # decisions a held uniform twist lasts (0.5 s)
    cooldown: 10       # decisions of the policy after a hold before the next may start
    gamma: 0.9         # per decision (a horizon of about 1 s)
    margin_cap: 1.0    # m: clearances beyond it count as safe as 1 m
    validation: 10     # every 10th rollout is held out of the fit and scores it
    epochs: 40
    batch_size: 512
    learning_rate: 1.0e-3
    width: 256
    depth: 3
