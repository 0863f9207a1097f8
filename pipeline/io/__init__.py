"""Readers: one module per recording format, each returning the canonical ``Sweep``."""
