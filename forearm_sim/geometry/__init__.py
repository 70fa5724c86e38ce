"""Muscle paths and model generation: MRI centroids, lines of action, and the MJCF generator."""
