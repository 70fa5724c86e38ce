"""Muscle laws and their integrator: activation, element curves, parameters (stated,
reconstructed, scaled) and the musculotendon step."""
