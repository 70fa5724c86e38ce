"""forearm-sim: a MuJoCo-based simulator of human forearm muscles after Riek (1996)."""

__version__ = "0.1.0"
