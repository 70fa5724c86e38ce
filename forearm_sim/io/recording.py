"""Rerun recordings (``run.rrd``) of a MuJoCo run, written headless with ``rr.save``.

Entity paths:

* ``world/bodies/<body>``: each body's pose per step (Transform3D, world frame; MuJoCo's
  wxyz quaternions converted to rerun's xyzw), with its geoms as static children
  ``world/bodies/<body>/<geom>`` (capsules, cylinders, boxes, spheres; wrap cylinders and
  helper sites hidden by group are skipped);
* ``world/tendons/<tendon>``: the tendon path (MuJoCo's wrap points) as a line strip
  coloured by muscle force (grey 0 N to red at Po);
* ``joints/<joint>/angle_rad`` and ``joints/<joint>/velocity_rad_s``: scalars;
* ``muscles/<muscle>/<series>``: force_N, activation, stimulation, cc_length_m,
  secf_stretch_m, tendon_length_m, tendon_strain, mtu_length_m; and any extra series
  under ``series/<name>``.

All on the ``sim_time`` timeline (seconds). The default blueprint puts the 3D view beside
one time-series panel per unit (N, m, rad, rad/s, ..., and dimensionless), so no panel
mixes units. The file is written as ``run.rrd.partial`` and renamed to ``run.rrd`` only
when complete.

Each run gets its own recording id, ``forearm_sim-<model name>-<random UUID>``: rerun
merges what shares an id, so two runs opened together (or joined with ``rerun rrd
merge``) must never share one; the model name tells them apart in the viewer.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

HIDDEN_GEOM_GROUPS = (3, 4, 5)


def _xyzw(wxyz) -> np.ndarray:
    q = np.asarray(wxyz, dtype=float)
    return q[..., [1, 2, 3, 0]]


# Scalar name endings -> unit (longest first); anything else is dimensionless.
UNITS = (
    ("_rad_s2", "rad/s²"),
    ("_rad_s", "rad/s"),
    ("_m_per_s", "m/s"),
    ("_Nm", "N m"),
    ("_rad", "rad"),
    ("_Pa", "Pa"),
    ("_N", "N"),
    ("_m", "m"),
)


def unit_of(key: str) -> str:
    """The unit a scalar's entity path ends in (``"1"`` when dimensionless)."""
    return next((unit for end, unit in UNITS if key.endswith(end)), "1")


def _body_name(model, i):
    return model.body(i).name or f"body{i}"


class RunRecorder:
    """Collects a run's samples and writes them to an .rrd file on :meth:`close`.

    Args:
        path: Final file path (``.../run.rrd``).
        model: The compiled model (geometry is read from it).
        max_tendon_rate: Tendon line strips are logged at most this often, Hz.
    """

    def __init__(self, path, model: mujoco.MjModel, *, max_tendon_rate: float = 200.0):
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self.model = model
        self.times: list[float] = []
        self.xpos: list[np.ndarray] = []
        self.xquat: list[np.ndarray] = []
        self.scalars: dict[str, list[float]] = {}
        self.strips: list[tuple[float, str, np.ndarray, float]] = []
        self._last_strip = -np.inf
        self._strip_period = 1.0 / max_tendon_rate
        model_name = bytes(model.names).split(b"\0", 1)[0].decode() or "model"
        self.recording_id = f"forearm_sim-{model_name}-{uuid.uuid4()}"

    def add(
        self,
        data: mujoco.MjData,
        scalars: dict[str, float],
        tendon_forces: dict[str, tuple[float, float]] | None = None,
    ) -> None:
        """Records one sample: body poses, named scalars, tendon paths (force, Po)."""
        self.times.append(float(data.time))
        self.xpos.append(data.xpos.copy())
        self.xquat.append(data.xquat.copy())
        for key, value in scalars.items():
            self.scalars.setdefault(key, []).append(float(value))
        if tendon_forces and data.time - self._last_strip >= self._strip_period - 1e-12:
            self._last_strip = data.time
            for name, (force, po) in tendon_forces.items():
                t = self.model.tendon(name).id
                adr, num = data.ten_wrapadr[t], data.ten_wrapnum[t]
                pts = data.wrap_xpos[adr : adr + num].reshape(-1, 3).copy()
                pts = pts[np.any(pts != 0.0, axis=1)]
                self.strips.append((float(data.time), name, pts, force / po))

    def _log_geometry(self, rec):
        m = self.model
        for g in range(m.ngeom):
            if m.geom_group[g] in HIDDEN_GEOM_GROUPS or m.geom_rgba[g, 3] == 0:
                continue
            body = _body_name(m, m.geom_bodyid[g])
            path = f"world/bodies/{body}/{m.geom(g).name or f'geom{g}'}"
            size = m.geom_size[g]
            color = (np.clip(m.geom_rgba[g], 0, 1) * 255).astype(np.uint8)
            pos, quat = m.geom_pos[g], _xyzw(m.geom_quat[g])
            kind = m.geom_type[g]
            if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
                rec.log(path, rr.Transform3D(translation=pos, quaternion=quat), static=True)
                rec.log(
                    path,
                    rr.Capsules3D(
                        lengths=[2 * size[1]],
                        radii=[size[0]],
                        translations=[[0, 0, -size[1]]],
                        colors=[color],
                    ),
                    static=True,
                )
            elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
                rec.log(path, rr.Transform3D(translation=pos, quaternion=quat), static=True)
                rec.log(
                    path,
                    rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[color]),
                    static=True,
                )
            elif kind == mujoco.mjtGeom.mjGEOM_BOX:
                rec.log(path, rr.Transform3D(translation=pos, quaternion=quat), static=True)
                rec.log(path, rr.Boxes3D(half_sizes=[size], colors=[color]), static=True)
            elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
                rec.log(path, rr.Transform3D(translation=pos, quaternion=quat), static=True)
                rec.log(
                    path, rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[color]), static=True
                )

    def close(self) -> Path:
        """Writes the file (``.partial`` first, renamed when complete); returns its path."""
        rec = rr.RecordingStream("forearm_sim", recording_id=self.recording_id)
        if self.partial.exists():
            self.partial.unlink()
        by_unit: dict[str, list[str]] = {}
        for key in self.scalars:
            by_unit.setdefault(unit_of(key), []).append(f"+ /{key}")
        panels = [
            rrb.TimeSeriesView(origin="/", contents=contents, name=f"[{unit}]")
            for unit, contents in by_unit.items()
        ]
        blueprint = rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="world", name="model"),
                rrb.Vertical(*panels) if panels else rrb.TextDocumentView(origin="/"),
                column_shares=[3, 2],
            ),
            collapse_panels=True,
        )
        rec.save(str(self.partial), default_blueprint=blueprint)
        try:
            rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            self._log_geometry(rec)
            if self.times:
                index = [rr.TimeColumn("sim_time", duration=np.asarray(self.times))]
                xpos, xquat = np.asarray(self.xpos), _xyzw(np.asarray(self.xquat))
                for b in range(1, self.model.nbody):
                    rec.send_columns(
                        f"world/bodies/{_body_name(self.model, b)}",
                        indexes=index,
                        columns=rr.Transform3D.columns(
                            translation=xpos[:, b], quaternion=xquat[:, b]
                        ),
                    )
                for key, values in self.scalars.items():
                    rec.send_columns(
                        key, indexes=index, columns=rr.Scalars.columns(scalars=np.asarray(values))
                    )
            for t, name, pts, rel in self.strips:
                rec.set_time("sim_time", duration=t)
                c = float(np.clip(rel, 0.0, 1.0))
                color = [int(150 + 105 * c), int(150 * (1 - c)), int(150 * (1 - c))]
                rec.log(
                    f"world/tendons/{name}", rr.LineStrips3D([pts], colors=[color], radii=[0.0012])
                )
            rec.flush()
        finally:
            rec.disconnect()
        os.replace(self.partial, self.path)
        return self.path
