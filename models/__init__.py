"""MJCF models shipped with forearm-sim (installed as ``forearm_sim.models``)."""

from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parent


def path(name: str) -> Path:
    """Path of a shipped model file, e.g. ``path("wrist.xml")``."""
    p = MODELS_DIR / name
    if not p.is_file():
        available = ", ".join(sorted(f.name for f in MODELS_DIR.glob("*.xml"))) or "none"
        raise FileNotFoundError(f"no model file {name!r} in {MODELS_DIR}; available: {available}")
    return p
