"""Package data: models of ptf-mujoco (loaded with importlib.resources)."""
