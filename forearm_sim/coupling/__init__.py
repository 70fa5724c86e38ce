"""The Hill muscle inside MuJoCo: native callbacks, struct offsets, and the rigs that step
a model."""
