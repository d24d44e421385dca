"""s2r: stage-wise acrobatic skills from MuJoCo simulation to the real Unitree Go1."""

__version__ = "0.1.0"
