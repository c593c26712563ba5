"""The OCR safety filter as a robot process on LCM: ``python -m ocr_node --model ocr_vn.onnx``.

Robot side only: numpy, onnxruntime, lcm and ``ocr_vn.runtime`` (never torch, jax or mujoco).

- ``ocr_node/lcmtypes/*.lcm``: the message types; ``ocr_node/ocr_lcm/`` is what
  ``lcm-gen -p --ppath ocr_node ocr_node/lcmtypes/*.lcm`` writes from them (committed; a test
  checks it is current).
- ``ocr_node.node``: ``SafetyNode``, the step from the latest messages to the safe twist and its
  status, with the fail-safes (no LCM in it).
- ``ocr_node.loop``: ``NodeLoop``, the node on LCM channels at the control rate, with its watchdog.
- ``ocr_node.replay``: event logs recorded and replayed through the node, and the figures of a
  replay (time to stop after an obstacle appears, false stops, time to resume).
- ``ocr_node.link``: the robot's side of the channels, and a filter for ``sim.episode`` episodes
  that goes through the node.
"""
