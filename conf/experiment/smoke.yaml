# @package _global_
# Tiny sizes for tests and quick checks: every stage finishes in well under a minute.
grid:
  shape: [21, 21, 12]
solver:
  accuracy: low
num_train: 4
num_val: 2
