# @package _global_
# The paper's sizes (meant for a GPU): 1,000 + 100 environments on (100, 100, 60) at very_high.
grid:
  shape: [100, 100, 60]
solver:
  accuracy: very_high
num_train: 1000
num_val: 100
