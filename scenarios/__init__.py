"""Package data: scenarios of ptf-mujoco (loaded with importlib.resources)."""
