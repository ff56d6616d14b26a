"""Package data: scenarios/sweeps of ptf-mujoco (loaded with importlib.resources)."""
