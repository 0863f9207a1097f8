"""MASSY articulation pipeline: EMA and video to the visual articulation models of MASSY."""

__version__ = "0.1.0"
