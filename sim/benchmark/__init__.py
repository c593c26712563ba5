"""The benchmark (paper Table III): its settings (``spec``), scenes (``conditions``), runner, result
files, report and replays of a cell's worst trials. ``python -m sim.benchmark`` runs it."""
