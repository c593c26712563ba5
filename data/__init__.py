"""Data stage: random environments, HJ reachability value grids and their file store (docs/data.md)."""
