"""Package data: scenarios/faults of ptf-mujoco (loaded with importlib.resources)."""
