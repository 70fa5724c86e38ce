"""forearm-sim: a MuJoCo-based simulator of human forearm muscles after Riek (1996)."""

from forearm_sim import _numba_cache

_numba_cache.install()  # before any kernel is compiled: see forearm_sim/_numba_cache.py

__version__ = "0.1.0"
