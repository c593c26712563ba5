"""The walking Unitree Go1: its MuJoCo model and scene (``model``) and our model-based trot (``trot``)."""
