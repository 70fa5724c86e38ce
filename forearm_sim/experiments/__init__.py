"""Experiments of the thesis, one code path each (shared by the CLI and the report)."""
