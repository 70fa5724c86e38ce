"""Centroid files: the validating reader and the geometry pipeline."""

import math
from importlib import resources

import numpy as np
import pytest
from numpy.testing import assert_allclose

from forearm_sim.errors import InputFileError
from forearm_sim.geometry import centroids as c
from forearm_sim.muscle.parameters import fpl
from forearm_sim.muscle.scaling import ecrb, muscle_from_centroids

DATA = resources.files("forearm_sim.data")


@pytest.fixture(scope="module")
def fpl_set():
    return c.read_centroids(DATA / "fpl_centroids.csv")


@pytest.fixture(scope="module")
def ecrb_set():
    return c.read_centroids(DATA / "ecrb_centroids.csv")


def test_fpl_example_reproduces_thesis_morphometry(fpl_set):
    assert fpl_set.muscle == "fpl" and "thumb fully extended" in fpl_set.posture
    assert "synthetic" in fpl_set.header
    assert_allclose(c.muscle_length(fpl_set), 0.1125, rtol=2e-3)  # 27.0 mm / 0.24
    assert_allclose(c.tendon_length(fpl_set), 0.1317, rtol=1e-4)
    assert_allclose(c.tendon_mean_csa(fpl_set), 8.42e-6, rtol=1e-4)
    lo = 0.24 * c.muscle_length(fpl_set)
    assert_allclose(
        c.pcsa(fpl_set, fiber_length=lo, pennation=math.radians(7)), 3.138e-4, rtol=1e-3
    )
    assert_allclose(
        c.muscle_volume(fpl_set), 3.138e-4 * 0.02701 / math.cos(math.radians(7)), rtol=1e-3
    )


def test_stretch_amplitudes_are_the_stated_fractions_of_the_belly(fpl_set):
    # Digest §2: 3, 5 and 10 deg at 8.6 mm are 0.4, 0.67 and 1.4 % of the FPL belly.
    belly = c.muscle_length(fpl_set)
    for deg, percent in ((3, 0.4), (5, 0.67), (10, 1.4)):
        assert_allclose(8.6e-3 * math.radians(deg) / belly * 100, percent, atol=0.07)


def test_ecrb_example_reproduces_thesis_morphometry(ecrb_set):
    assert_allclose(c.muscle_length(ecrb_set) * 0.38, 0.0786, rtol=1e-4)
    assert_allclose(c.path_length(ecrb_set), 0.296, rtol=1e-4)  # at the neutral wrist
    assert_allclose(c.tendon_mean_csa(ecrb_set), 11.5e-6, rtol=1e-4)
    assert_allclose(c.pcsa(ecrb_set, fiber_length=0.0786) * 51.4e4, 199.4, rtol=1e-4)


def test_segment_length_is_euclidean_with_pitch(fpl_set):
    pts = fpl_set.muscle_xyz[fpl_set.has_muscle]
    d = np.diff(pts, axis=0)
    assert_allclose(d[:, 0], 0.0055, rtol=1e-9)  # Δz = pitch along the limb
    assert_allclose(c.muscle_length(fpl_set), np.sum(np.sqrt((d**2).sum(axis=1))))


PIPELINE_FIELDS = (
    "max_isometric_force",
    "optimal_fiber_length",
    "tendon_slack_length",
    "tendon_csa",
    "hill_a",
    "hill_b",
    "secf_stiffness_max",
)


@pytest.mark.parametrize(
    "name, kwargs, reference",
    [
        ("fpl", dict(fiber_to_muscle=0.24, pennation=math.radians(7)), fpl),
        ("ecrb", dict(fiber_to_muscle=0.38, anchor_at_path_length=True), ecrb),
    ],
)
def test_pipeline_builds_the_muscles(name, kwargs, reference):
    built = muscle_from_centroids(DATA / f"{name}_centroids.csv", **kwargs)
    ref = reference()
    for field in PIPELINE_FIELDS:
        assert_allclose(getattr(built, field), getattr(ref, field), rtol=1e-5, err_msg=field)


HEADER = "# muscle: x\n# posture: p\n"
COLS = "slice,muscle_x_mm,muscle_y_mm,muscle_area_mm2,tendon_x_mm,tendon_y_mm,tendon_area_mm2\n"


def write(tmp_path, text, name="bad.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_slice_index_form_and_pitch(tmp_path):
    p = write(
        tmp_path, HEADER + "# pitch_mm: 5\n" + COLS + "0,0,0,10,,,\n1,0,0,10,,,\n2,,,,0,1,3\n"
    )
    s = c.read_centroids(p)
    assert_allclose(s.position, [0, 0.005, 0.010])
    assert_allclose(c.muscle_volume(s), 20e-6 * 0.005)


@pytest.mark.parametrize(
    "body, message",
    [
        (COLS + "0,0,0,10,,,\n", r"header entry '# muscle: ...' is missing"),
        (
            HEADER + COLS.replace("muscle_y_mm", "muscle_z_mm") + "0,0,0,10,,,\n",
            r"bad.csv, line 3, column 'muscle_z_mm': unknown column",
        ),
        (
            HEADER + COLS + "0,0,0,10,,,\n1,0,abc,10,,,\n",
            r"bad.csv, line 5, column 'muscle_y_mm': not a number: 'abc'",
        ),
        (
            HEADER + COLS + "0,0,0,10,,,\n1,0,,10,,,\n",
            r"bad.csv, line 5, column 'muscle_y_mm': missing value",
        ),
        (
            HEADER + COLS + "1,0,0,10,,,\n0,0,0,10,,,\n",
            r"bad.csv, line 5, column 'slice': slices must increase strictly",
        ),
        (HEADER + COLS + "0,0,0,-1,,,\n", r"line 4, column 'muscle_area_mm2': area must be > 0"),
        (HEADER + COLS + "0,0,0,10,,\n", r"line 4: has 6 cells, expected 7"),
        (HEADER + COLS + "0,,,,,,\n", r"line 4: slice shows neither muscle nor tendon"),
        (HEADER + COLS + "0,0,nan,10,,,\n", r"column 'muscle_y_mm': not a finite number: 'nan'"),
        (
            HEADER + "# pitch_mm: -2\n" + COLS + "0,0,0,10,,,\n",
            r"header pitch_mm must be a number > 0",
        ),
        (
            HEADER + "position_mm,slice\n",
            r"needs exactly one of the columns 'slice' or 'position_mm'",
        ),
        (HEADER + COLS, r"no data rows"),
    ],
)
def test_bad_files_are_rejected_with_file_line_column(tmp_path, body, message):
    p = write(tmp_path, body)
    with pytest.raises(InputFileError, match=message):
        c.read_centroids(p)


def test_missing_file(tmp_path):
    with pytest.raises(InputFileError, match=r"nope.csv: does not exist"):
        c.read_centroids(tmp_path / "nope.csv")


def test_write_read_round_trip(tmp_path, fpl_set):
    p = tmp_path / "copy.csv"
    mm = 1e3
    c.write_centroids(
        p,
        header=fpl_set.header,
        position_mm=fpl_set.position * mm,
        muscle=(
            fpl_set.muscle_xyz[:, 1] * mm,
            fpl_set.muscle_xyz[:, 2] * mm,
            fpl_set.muscle_area * 1e6,
        ),
        tendon=(
            fpl_set.tendon_xyz[:, 1] * mm,
            fpl_set.tendon_xyz[:, 2] * mm,
            fpl_set.tendon_area * 1e6,
        ),
    )
    again = c.read_centroids(p)
    assert_allclose(c.path_length(again), c.path_length(fpl_set), rtol=1e-6)
