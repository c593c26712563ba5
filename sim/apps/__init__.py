"""The Hydra entry points of one episode: ``python -m sim.apps.episode`` and ``python -m sim.apps.teleop``."""
