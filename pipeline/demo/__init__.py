"""The virtual speaker: the demo corpus with known ground truth, apart from the method."""
