"""MRI cross-section centroids of a muscle: file format, validating reader, geometry.

File format (CSV, UTF-8)::

    # muscle: fpl
    # posture: forearm supinated, thumb fully extended
    # frame: model
    # pitch_mm: 5.5
    # joint_origin_mm: 0 0 0
    # note: free text (any number of lines)
    slice,muscle_x_mm,muscle_y_mm,muscle_area_mm2,tendon_x_mm,tendon_y_mm,tendon_area_mm2
    0,1.2,-9.0,35.1,,,
    ...

* Header lines start with ``#`` and hold ``key: value``; ``muscle`` and ``posture`` are
  required, ``pitch_mm`` defaults to 5.5 (5 mm slices + 0.5 mm gap), ``joint_origin_mm``
  (the joint centre in MRI coordinates, x y z) to ``0 0 0``.
* The first other line names the columns. The slice coordinate is either ``slice`` (an
  integer index, position = index x pitch) or ``position_mm`` (along the long axis).
  Slices must increase strictly, proximal to distal.
* The six centroid columns give the muscle's and the tendon's centroid (x, y in the slice
  plane, mm) and area (mm^2). A structure absent from a slice leaves all three of its cells
  empty; a partly filled triple is a missing value and an error. Areas must be > 0.

MRI coordinates (x, y, z = slice position) map to the model frame as
model = (z, x, y) - joint_origin, in metres: the model's x runs along the limb (distal
positive), the slice plane holds model y and z.

Geometry (chapter 2 methods): segment length r = sqrt(Δx² + Δy² + Δz²) between centroids
of successive slices; muscle length is the sum along the muscle centroids, tendon length
the sum along the tendon centroids; volume = Σ area x pitch; PCSA = volume cos(pennation)
/ fibre length; the line of action runs through the muscle centroids, then the tendon
centroids of the slices distal to the last muscle slice.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from forearm_sim.errors import InputFileError
from forearm_sim.io.tables import read_table

DEFAULT_PITCH_MM = 5.5
CENTROID_COLUMNS = (
    "muscle_x_mm",
    "muscle_y_mm",
    "muscle_area_mm2",
    "tendon_x_mm",
    "tendon_y_mm",
    "tendon_area_mm2",
)
SLICE_COLUMNS = ("slice", "position_mm")
REQUIRED_HEADER = ("muscle", "posture")


@dataclasses.dataclass(frozen=True)
class CentroidSet:
    """Cross-section centroids of one muscle, in the model frame (SI units).

    Attributes:
        muscle: Muscle name from the header.
        posture: Posture of the scan.
        header: All header entries.
        position: Slice positions along the limb axis in the model frame, m, shape (n,).
        muscle_xyz: Muscle centroids in the model frame, m, shape (n, 3); NaN where absent.
        muscle_area: m^2, shape (n,); NaN where absent.
        tendon_xyz: Tendon centroids, m, shape (n, 3); NaN where absent.
        tendon_area: m^2, shape (n,); NaN where absent.
        pitch: Slice pitch, m.
        path: Source file.
    """

    muscle: str
    posture: str
    header: dict
    position: np.ndarray
    muscle_xyz: np.ndarray
    muscle_area: np.ndarray
    tendon_xyz: np.ndarray
    tendon_area: np.ndarray
    pitch: float
    path: Path | None = None

    @property
    def has_muscle(self) -> np.ndarray:
        return np.isfinite(self.muscle_area)

    @property
    def has_tendon(self) -> np.ndarray:
        return np.isfinite(self.tendon_area)


def _path_length(points: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


def muscle_length(c: CentroidSet) -> float:
    """Length along the muscle centroids, m."""
    return _path_length(c.muscle_xyz[c.has_muscle])


def tendon_length(c: CentroidSet) -> float:
    """Length along the tendon centroids, m."""
    return _path_length(c.tendon_xyz[c.has_tendon])


def muscle_volume(c: CentroidSet) -> float:
    """Σ muscle area x pitch, m^3."""
    return float(np.sum(c.muscle_area[c.has_muscle]) * c.pitch)


def tendon_mean_csa(c: CentroidSet) -> float:
    """Mean tendon cross-sectional area over the slices that show it, m^2."""
    return float(np.mean(c.tendon_area[c.has_tendon]))


def pcsa(c: CentroidSet, *, fiber_length: float, pennation: float = 0.0) -> float:
    """Physiological cross-sectional area, volume cos(pennation) / fibre length, m^2."""
    if not fiber_length > 0:
        raise ValueError(f"fiber_length must be > 0 m, got {fiber_length!r}")
    return muscle_volume(c) * math.cos(pennation) / fiber_length


def line_of_action(c: CentroidSet) -> np.ndarray:
    """Muscle centroids, then the tendon centroids distal to the last muscle slice.

    Returns:
        Points in the model frame, m, shape (k, 3), proximal to distal.
    """
    last_muscle = int(np.flatnonzero(c.has_muscle)[-1]) if c.has_muscle.any() else -1
    distal_tendon = c.has_tendon & (np.arange(len(c.position)) > last_muscle)
    return np.vstack([c.muscle_xyz[c.has_muscle], c.tendon_xyz[distal_tendon]])


def path_length(c: CentroidSet) -> float:
    """Musculotendon length along the line of action, m."""
    return _path_length(line_of_action(c))


def read_centroids(path) -> CentroidSet:
    """Reads and validates a centroid file (format in the module docstring) with the
    package's table reader (:func:`forearm_sim.io.tables.read_table`).

    Raises:
        InputFileError: naming the file, line and column of the first problem.
    """
    path = Path(path)
    table = read_table(
        path,
        required=CENTROID_COLUMNS,
        one_of=(SLICE_COLUMNS,),
        allowed=frozenset((*SLICE_COLUMNS, *CENTROID_COLUMNS)),
        blank=CENTROID_COLUMNS,
        required_meta=REQUIRED_HEADER,
        repeatable=("note",),
        meta_keys=("pitch_mm", "joint_origin_mm"),
    )
    header = {k: v for k, (v, _) in table.meta.items()}
    pitch_mm = _header_float(table, "pitch_mm", DEFAULT_PITCH_MM)
    origin_mm = _header_origin(table)
    slice_col = next(c for c in SLICE_COLUMNS if c in table.columns)
    pos = table.columns[slice_col].copy()
    vals = np.column_stack([table.columns[c] for c in CENTROID_COLUMNS])
    for r in range(len(pos)):
        if slice_col == "slice":
            if pos[r] != int(pos[r]):
                raise table.error("slice index must be an integer", row=r, column="slice")
            pos[r] *= pitch_mm
        for group in (0, 3):
            filled = [not math.isnan(v) for v in vals[r, group : group + 3]]
            if any(filled) and not all(filled):
                raise table.error(
                    "missing value (a structure present in a slice needs x, y and area)",
                    row=r,
                    column=CENTROID_COLUMNS[group + filled.index(False)],
                )
            if all(filled) and vals[r, group + 2] <= 0:
                raise table.error(
                    f"area must be > 0 mm^2, got {vals[r, group + 2]!r}",
                    row=r,
                    column=CENTROID_COLUMNS[group + 2],
                )
        if np.all(np.isnan(vals[r])):
            raise table.error("slice shows neither muscle nor tendon", row=r)
        if r > 0 and pos[r] <= pos[r - 1]:
            raise table.error(
                "slices must increase strictly (proximal to distal)", row=r, column=slice_col
            )

    _check_magnitudes(table, pos, vals, origin_mm, slice_col)

    def to_model(x, y):
        mri = np.column_stack([x, y, pos]) - origin_mm
        return mri[:, [2, 0, 1]] * 1e-3

    return CentroidSet(
        muscle=header["muscle"],
        posture=header["posture"],
        header=header,
        position=(pos - origin_mm[2]) * 1e-3,
        muscle_xyz=to_model(vals[:, 0], vals[:, 1]),
        muscle_area=vals[:, 2] * 1e-6,
        tendon_xyz=to_model(vals[:, 3], vals[:, 4]),
        tendon_area=vals[:, 5] * 1e-6,
        pitch=pitch_mm * 1e-3,
        path=path,
    )


# What a file must hold to define a musculotendon: a belly with a volume and a length
# (3 slices: two segments), a tendon with a length (2 slices); coordinates and areas of a
# human forearm (it is under 500 mm long; its whole cross-section is under 5000 mm^2).
MIN_MUSCLE_SLICES = 3
MIN_TENDON_SLICES = 2
MAX_COORDINATE_MM = 1000.0
MAX_AREA_MM2 = 5000.0


def check_defines_a_muscle(c: CentroidSet) -> CentroidSet:
    """``c``, or an InputFileError naming its file if it has too few muscle or tendon
    slices to define a musculotendon (used by the model generator and the scaling)."""
    for name, n, least in (
        ("muscle", int(c.has_muscle.sum()), MIN_MUSCLE_SLICES),
        ("tendon", int(c.has_tendon.sum()), MIN_TENDON_SLICES),
    ):
        if n < least:
            raise InputFileError(
                c.path or c.muscle,
                f"has {n} {name} slice(s); a muscle needs at least {least} to define its "
                f"{name} length",
            )
    return c


def _check_magnitudes(table, pos, vals, origin_mm, slice_column):
    coords = {
        slice_column: pos,
        "muscle_x_mm": vals[:, 0],
        "muscle_y_mm": vals[:, 1],
        "tendon_x_mm": vals[:, 3],
        "tendon_y_mm": vals[:, 4],
    }
    for column, v in coords.items():
        big = np.flatnonzero(np.abs(v) > MAX_COORDINATE_MM)
        if big.size:
            raise table.error(
                f"{v[big[0]]:g} mm is beyond ±{MAX_COORDINATE_MM:g} mm (not a forearm in mm)",
                row=int(big[0]),
                column=column,
            )
    if np.any(np.abs(origin_mm) > MAX_COORDINATE_MM):
        raise InputFileError(
            table.path,
            "joint_origin_mm is beyond ±1000 mm",
            line=_meta_line(table, "joint_origin_mm"),
        )
    for column, v in (("muscle_area_mm2", vals[:, 2]), ("tendon_area_mm2", vals[:, 5])):
        big = np.flatnonzero(v > MAX_AREA_MM2)
        if big.size:
            raise table.error(
                f"{v[big[0]]:g} mm^2 is beyond {MAX_AREA_MM2:g} mm^2 (not a forearm muscle)",
                row=int(big[0]),
                column=column,
            )


def _meta_line(table, key):
    return table.meta[key][1] if key in table.meta else None


def _header_float(table, key, default):
    if key not in table.meta:
        return default
    text, line = table.meta[key]
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise InputFileError(
            table.path, f"header {key} must be a number > 0, got {text!r}", line=line
        )
    return value


def _header_origin(table) -> np.ndarray:
    """The joint centre in MRI coordinates, mm, shape (3,)."""
    text = table.meta.get("joint_origin_mm", ("0 0 0", None))[0]
    try:
        origin_mm = np.array([float(v) for v in text.split()])
        if origin_mm.shape != (3,) or not np.all(np.isfinite(origin_mm)):
            raise ValueError
    except ValueError:
        raise InputFileError(
            table.path,
            "header joint_origin_mm must be three numbers (x y z)",
            line=_meta_line(table, "joint_origin_mm"),
        ) from None
    return origin_mm


def write_centroids(path, *, header: dict, position_mm, muscle, tendon) -> None:
    """Writes a centroid file.

    Args:
        header: Header entries (``muscle`` and ``posture`` required).
        position_mm: Slice positions, mm, shape (n,); written as slice indices when they
            are whole multiples of ``header['pitch_mm']``, else as ``position_mm``.
        muscle: (x mm, y mm, area mm^2) arrays of shape (n,), NaN where absent.
        tendon: The same for the tendon.
    """
    pitch = float(header.get("pitch_mm", DEFAULT_PITCH_MM))
    idx = np.asarray(position_mm) / pitch
    as_index = np.allclose(idx, np.round(idx), atol=1e-9)
    lines = [f"# {k}: {v}" for k, v in header.items()]
    lines.append(",".join(["slice" if as_index else "position_mm", *CENTROID_COLUMNS]))

    def fmt(v):
        return "" if not np.isfinite(v) else f"{v:.4f}"

    for i in range(len(position_mm)):
        first = str(int(round(idx[i]))) if as_index else f"{position_mm[i]:.4f}"
        cells = [fmt(a[i]) for a in (*muscle, *tendon)]
        lines.append(",".join([first, *cells]))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
