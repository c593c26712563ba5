"""Data stage: random environments, HJ reachability value grids and their file store (SPEC sections 2-5)."""
