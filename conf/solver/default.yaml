# Backward reachable tube solve (docs/data.md). accuracy: low | medium | high | very_high.
accuracy: medium
horizon: 2.0              # s; V(x, -horizon) is stored as converged
convergence_window: 0.5   # s; the change of V over the last window is recorded per environment
