"""The ABS baseline (He et al., "Agile But Safe"; paper Table III's first block, docs/abs.md).

- ``features``: what the agile policy and the reach-avoid network read, from a pose estimate, a
  scan and the goal (numpy only, shared by training and deployment).
- ``runtime``: the exported policy as a nominal controller (``planner=ABS``) and the reach-avoid
  filter with its recovery search (``filter=abs``), on ONNX Runtime.
- ``env``, ``train``: the disc's Gymnasium environment over the benchmark's MuJoCo episodes and
  the trainer (``python -m sim.abs_baseline``: PPO, then the reach-avoid value on the trained
  policy's rollouts, then the ONNX files).
"""
