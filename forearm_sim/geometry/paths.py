"""Muscle paths over joints: the **capstan** (constant moment arm).

A wrap cylinder of radius r, coaxial with the hinge, sits on the proximal body. The
tendon arrives on a straight line tangent to it, wraps, and ends at an anchor site on the
distal body 1 % outside the radius, placed so that the wrapped arc stays between 0 and
180 deg over the whole joint range. A sidesite at the arc's mid-direction picks the wrap
side. Every point of that segment lies at one axial coordinate, so the path is planar:
turning the joint by dθ changes the wrapped arc, and nothing else, by r dθ. This is the
thesis's Landsmeer model I (tendon held on the condylar head; excursion E = r θ) with
constant moment arm r.

Capstan frame: ``e1`` points distally, ``e2`` to the side of the limb the tendon runs on,
``n = e1 x e2``. The tendon arrives along q = r (coordinates p e1 + q e2) heading +e1 and
wraps from φ = 90 deg towards smaller φ. A hinge whose axis is +n shortens the tendon with
positive angle; one whose axis is -n lengthens it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

ANCHOR_RADIUS_FACTOR = 1.01
SIDESITE_RADIUS_FACTOR = 1.5


def xml_vector(x) -> str:
    """A vector as MJCF attribute text (6 significant digits, tiny values as 0)."""
    return " ".join(f"{float(c):.6g}" if abs(c) > 1e-12 else "0" for c in x)


@dataclasses.dataclass(frozen=True)
class Capstan:
    """A constant-moment-arm wrap (see the module docstring).

    Attributes:
        name: Prefix of the geom and site names.
        radius: Moment arm, m.
        e1: Distal direction, shape (3,).
        e2: Side of the limb the tendon runs on, shape (3,).
        axial: Axial coordinate of the tendon plane along n = e1 x e2, m.
        arc0: Wrapped arc at joint angle 0, rad.
        approach: Distance of the approach site proximal of the axis, m.
    """

    name: str
    radius: float
    e1: tuple
    e2: tuple
    axial: float
    arc0: float
    approach: float

    @property
    def n(self) -> np.ndarray:
        return np.cross(self.e1, self.e2)

    def _point(self, radius, phi):
        e1, e2 = np.asarray(self.e1, float), np.asarray(self.e2, float)
        return radius * (math.cos(phi) * e1 + math.sin(phi) * e2) + self.axial * self.n

    def approach_site(self) -> np.ndarray:
        e1, e2 = np.asarray(self.e1, float), np.asarray(self.e2, float)
        return -self.approach * e1 + self.radius * e2 + self.axial * self.n

    def anchor_site(self) -> np.ndarray:
        delta = math.acos(1.0 / ANCHOR_RADIUS_FACTOR)
        return self._point(ANCHOR_RADIUS_FACTOR * self.radius, math.pi / 2 - self.arc0 - delta)

    def side_site(self) -> np.ndarray:
        return self._point(SIDESITE_RADIUS_FACTOR * self.radius, math.pi / 2 - self.arc0 / 2)

    def arc(self, angle: float, *, lengthens: bool) -> float:
        """Wrapped arc at a joint angle, rad."""
        return self.arc0 + angle if lengthens else self.arc0 - angle

    def geom_xml(self) -> str:
        return (
            f'<geom name="{self.name}_wrap" class="wrap" type="cylinder" '
            f'size="{self.radius:.6g} 0.003" pos="{xml_vector(self.axial * self.n)}" '
            f'zaxis="{xml_vector(self.n)}"/>'
        )

    def side_xml(self) -> str:
        return (
            f'<site name="{self.name}_side" class="wrapside" pos="{xml_vector(self.side_site())}"/>'
        )

    def shortens(self, axis) -> bool:
        """Whether turning a hinge of this ``axis`` (shape (3,)) by a positive angle
        shortens the tendon (the axis along +n; see the module docstring)."""
        return float(np.dot(np.asarray(axis, float), self.n)) > 0.0
