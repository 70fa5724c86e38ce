"""Typed options of the experiments (one definition each; the CLI's choices derive from
these). Kept free of heavy imports so that parsing a command line stays fast."""

from __future__ import annotations

import enum
import typing
from typing import Literal

InertialLoad = Literal["small", "medium", "large"]
"""The thesis's load-bar masses at 7 cm (Ismall/Imed/Ilarge: 50, 100, 200 g, ch.3 §2.5.2)."""
LOAD_NAMES: tuple[InertialLoad, ...] = typing.get_args(InertialLoad)


AMPLITUDE_RANGE_DEG = (1e-3, 30.0)
"""Stretch rotation, deg, closed at both ends. Below 0.001° the torque change nears
round-off: the FPL's static stiffness at 0.75 N m is the same to 1e-5 from 0.001° to
1e-6°, off by 3e-4 at 1e-8° and meaningless at 1e-300°."""
DURATION_RANGE_MS = (0.0, 1000.0)
"""Stretch ramp duration, ms: open below, closed above."""


class Direction(str, enum.Enum):
    """Which way the torque motor turns the joint in a stretch experiment."""

    STRETCH = "stretch"
    """Lengthens the muscle."""
    RELEASE = "release"
    """Shortens it."""


class Variant(str, enum.Enum):
    """Backhand replay variants (:mod:`forearm_sim.experiments.backhand`)."""

    DYNAMIC = "dynamic"
    """Both joints move as recorded."""
    ISOMETRIC = "isometric"
    """Both joints held at their initial angles."""
    FLEXION_EXTENSION = "flexion-extension"
    """Deviation held at its initial angle."""
    DEVIATION = "deviation"
    """Flexion held at its initial angle."""
