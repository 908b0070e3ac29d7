"""Sequences: scripted ground truth (the seed of the synthetic data engine)."""
from vistracker_ros.data.scripted import scripted_carry

__all__ = ["scripted_carry"]
