"""Muscle files (forearm_sim.io.muscle_file) and --muscle-file: round trip, the subject's
muscle in the rigs, tasks and commands (geometry kept), and a message for every bad file."""

import dataclasses
import json
import re

import pytest
from conftest import cli_in_process
from numpy.testing import assert_allclose

from forearm_sim import registry, tasks
from forearm_sim.coupling import callbacks
from forearm_sim.coupling.simulation import Rig
from forearm_sim.errors import InputFileError, ParameterError
from forearm_sim.experiments import sensitivity
from forearm_sim.io.muscle_file import FIELDS, read_muscle_file, write_muscle_file
from forearm_sim.muscle.musculotendon import Musculotendon
from forearm_sim.muscle.parameters import (
    ForceLengthAxis,
    Note,
    Provenance,
    TendonModel,
    fpl,
)
from forearm_sim.muscle.scaling import ecrb
from forearm_sim.muscle.variation import with_changes

PO = fpl().max_isometric_force


def estimated(params, changes):
    """``params`` changed by ``changes`` (fractions, as with_changes), their notes marked
    estimated (with characters a TOML string must escape in the source)."""
    changed = with_changes(Musculotendon(params), changes, relative=True).params
    notes = dict(changed.notes)
    for name in changes:
        unit = notes[name].unit
        notes[name] = Note(unit, Provenance.ESTIMATED, 'quick release "S01"\\run 2, ±3 %')
    return changed.replace(notes=notes)


def stronger_fpl():
    """FPL with Po +20 %, estimated."""
    return estimated(fpl(), {"max_isometric_force": 0.2})


@pytest.fixture
def stronger(tmp_path):
    path = tmp_path / "muscle.toml"
    write_muscle_file(path, stronger_fpl(), comment="Po +20 %\nfor the tests")
    return path


@pytest.mark.parametrize(
    "params",
    [
        fpl(),
        ecrb(),
        fpl(tendon_model=TendonModel.CURVE, force_length_axis=ForceLengthAxis.CC),
        estimated(ecrb(), {"max_isometric_force": 0.13, "hill_a": -0.2, "hill_b": 0.01}),
    ],
    ids=["fpl", "ecrb", "fpl_curve_cc", "ecrb_estimated"],
)
def test_write_then_read_gives_the_parameters_exactly(tmp_path, params):
    path = tmp_path / "muscle.toml"
    write_muscle_file(path, params, comment="a comment")
    back = read_muscle_file(path)
    assert back == params  # every field, floats bit for bit
    for name in FIELDS:
        assert getattr(back, name) == getattr(params, name), name
        assert back.notes[name] == params.notes[name], name
    assert back.info()["max_shortening_velocity"]["unit"] == "m/s"


def test_estimated_provenance_shows_in_info(capsys, stronger):
    from forearm_sim.cli import main

    assert main(["info", "--muscle-file", str(stronger), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert list(data["muscles"]) == ["fpl"]
    po = data["muscles"]["fpl"]["max_isometric_force"]
    assert po["provenance"] == "estimated" and po["value"] == 1.2 * PO
    assert data["muscles"]["fpl"]["hill_a"]["provenance"] == "stated"
    assert data["registry"]["fpl"]["rule"] == f"muscle file {stronger}"
    assert main(["info", "--muscle-file", str(stronger)]) == 0
    assert re.search(r"max_isometric_force +193\.56 N +estimated", capsys.readouterr().out)


def test_a_stronger_muscle_file_gives_a_stronger_isometric_peak(tmp_path, capsys, stronger):
    from forearm_sim.experiments import mujoco_runs
    from forearm_sim.io.output import read_manifest
    from forearm_sim.muscle import signals

    peaks = {}
    for label, extra in (("default", []), ("file", ["--muscle-file", stronger])):
        out = tmp_path / label
        rc, err = cli_in_process(capsys, "isometric", "--preset", "slow", *extra, "--out", out)
        assert rc == 0, err
        peaks[label] = json.loads((out / "summary.json").read_text())["peak_force_N"]
    # The isometric lock is a soft MuJoCo equality: it yields 1.48 mrad under the
    # default's peak and 1.77 mrad under the stronger muscle's, which moves the muscle
    # 2.5 um along its F-L curve: 3.1e-5 off the exact ratio, hence 1e-4.
    assert_allclose(peaks["file"] / peaks["default"], 1.20, rtol=1e-4)
    # Bit for bit the run of the same change made with changes= (one code path).
    t, u = signals.isometric_stimulation("slow")
    by_changes = mujoco_runs.isometric(t, u, changes={"max_isometric_force": 1.2 * PO})
    assert_allclose(peaks["file"], by_changes.summary["peak_force_N"], rtol=1e-12)
    inputs = read_manifest(tmp_path / "file")["inputs"]
    assert [i["path"] for i in inputs] == [str(stronger.absolute())]


def test_rig_and_task_carry_the_file_muscle_in_the_same_body(tmp_path, stronger):
    # A file whose reference length says otherwise: the body's is kept.
    elsewhere = tmp_path / "elsewhere.toml"
    write_muscle_file(elsewhere, stronger_fpl().replace(mtu_reference_length=0.2))
    default = Rig.thumb()
    reference = default.muscles["fpl"].muscle.reference_mtu_length()
    default.close()
    assert_allclose(reference, 0.16651, atol=1e-5)  # FPL anchored at 0.52 rad
    for path in (stronger, elsewhere):
        rig = Rig.thumb(muscle_file=path)
        try:
            muscle = rig.muscles["fpl"].muscle
            assert muscle.params.max_isometric_force == 1.2 * PO
            assert muscle.reference_mtu_length() == reference
            rig.reset({"ip": registry.muscle("fpl").reference_angle()})
            assert_allclose(rig.muscles["fpl"].mtu_length(rig.data), reference, atol=1e-12)
        finally:
            rig.close()
    env = tasks.load("thumb_stretch", muscle_file=elsewhere)
    muscle = callbacks.muscle(env.physics.model.ptr, "fpl").muscle
    assert muscle.params.max_isometric_force == 1.2 * PO
    assert muscle.reference_mtu_length() == reference
    # changes= apply on top of the file's muscle.
    rig = Rig.thumb(muscle_file=stronger, changes={"hill_a": 150.0})
    try:
        p = rig.muscles["fpl"].muscle.params
        assert (p.max_isometric_force, p.hill_a) == (1.2 * PO, 150.0)
    finally:
        rig.close()


def test_a_wrist_muscle_file_replaces_that_wrist_muscle_only(tmp_path):
    from forearm_sim.muscle.prime_movers import prime_mover

    path = tmp_path / "ecrl.toml"
    write_muscle_file(path, estimated(prime_mover("ecrl"), {"hill_b": 0.1}))
    rig = Rig.wrist(muscle_file=path)
    try:
        got = {n: h.muscle.params for n, h in rig.muscles.items()}
    finally:
        rig.close()
    assert got["ecrl"].hill_b == prime_mover("ecrl").hill_b * 1.1
    assert got["ecrb"] == ecrb().replace(mtu_reference_length=None)
    with pytest.raises(ParameterError) as info:
        Rig.thumb(muscle_file=path)
    assert str(info.value) == (
        f"muscle_file {str(path)!r} holds ecrl, which is not in the thumb model (its muscles: fpl)"
    )
    with pytest.raises(ValueError, match="^muscle 'ecrb' cannot take the parameters of 'ecrl'$"):
        registry.muscle("ecrb").musculotendon(params=read_muscle_file(path))


def test_sensitivity_starts_from_the_file_muscle(tmp_path, stronger):
    base = sensitivity.base_muscle()
    muscle = sensitivity.base_muscle(muscle_file=stronger)
    assert muscle.params.max_isometric_force == 1.2 * PO
    assert muscle.reference_mtu_length() == base.reference_mtu_length()
    assert muscle.activation == base.activation
    path = tmp_path / "ecrb.toml"
    write_muscle_file(path, ecrb())
    with pytest.raises(ParameterError, match=r"holds ecrb; the sensitivity contraction is FPL"):
        sensitivity.base_muscle(muscle_file=path)


def _edit(text, field, key, line):
    """``text`` with the ``key = ...`` line of table ``[parameters.<field>]`` replaced by
    ``line`` (removed if None)."""
    head, rest = text.split(f"[parameters.{field}]\n", 1)
    block, sep, tail = rest.partition("\n\n")
    lines = [ln for ln in block.splitlines() if not ln.startswith(f"{key} = ")]
    if line is not None:
        lines.append(line)
    return f"{head}[parameters.{field}]\n" + "\n".join(lines) + sep + tail


def _drop_table(text, field):
    head, rest = text.split(f"[parameters.{field}]\n", 1)
    return head + rest.partition("\n\n")[2]


NAMES = ", ".join(registry.names())
BAD_FILES = [
    (
        lambda t: t.replace("format = ", "format = \n"),
        "not TOML: Invalid value (at line 6, column 10)",
    ),
    (
        lambda t: t.replace('"forearm-sim muscle 1"', '"forearm-sim muscle 2"'),
        "format must be 'forearm-sim muscle 1', got 'forearm-sim muscle 2'",
    ),
    (
        lambda t: t.replace('format = "forearm-sim muscle 1"\n', ""),
        "format must be 'forearm-sim muscle 1', it is missing",
    ),
    (
        lambda t: t.replace('muscle = "fpl"', 'muscle = "fdp"'),
        f"muscle 'fdp' is not registered; choose one of {NAMES}",
    ),
    (lambda t: _drop_table(t, "hill_a"), "parameters.hill_a is missing"),
    (
        lambda t: t + '\n[parameters.hill_c]\nvalue = 1.0\nunit = "N"\nprovenance = "stated"\n',
        f"parameters.hill_c: unknown parameter; the parameters are {', '.join(FIELDS)}",
    ),
    (
        lambda t: _edit(t, "hill_b", "value", "value = nan"),
        "parameters.hill_b: value must be a finite number, got nan",
    ),
    (
        lambda t: _edit(t, "hill_b", "value", 'value = "0.3"'),
        "parameters.hill_b: value must be a finite number, got '0.3'",
    ),
    (
        lambda t: _edit(t, "tendon_model", "value", 'value = "spring"'),
        "parameters.tendon_model: value must be one of line, curve, got 'spring'",
    ),
    (
        lambda t: _edit(t, "hill_a", "unit", 'unit = "kN"'),
        "parameters.hill_a: unit must be 'N', got 'kN'",
    ),
    (
        lambda t: _edit(t, "hill_a", "unit", None),
        "parameters.hill_a: unit is missing",
    ),
    (
        lambda t: _edit(t, "hill_a", "provenance", 'provenance = "guessed"'),
        "parameters.hill_a: provenance must be one of stated, derived, reconstructed, "
        "estimated, got 'guessed'",
    ),
    (
        lambda t: _edit(t, "hill_a", "value", "value = -140.0"),
        "parameter hill_a must be > 0, got -140.0",
    ),
    (
        lambda t: _edit(t, "eccentric_saturation", "value", "value = 0.9"),
        "parameter eccentric_saturation (Ps/Po) must be > 1, got 0.9",
    ),
]


@pytest.mark.parametrize("edit, message", BAD_FILES)
def test_every_bad_muscle_file_exits_2_naming_file_and_parameter(tmp_path, capsys, edit, message):
    good = tmp_path / "good.toml"
    write_muscle_file(good, fpl())
    path = tmp_path / "muscle.toml"
    path.write_text(edit(good.read_text(encoding="utf-8")), encoding="utf-8")
    with pytest.raises(InputFileError) as info:
        read_muscle_file(path)
    assert str(info.value) == f"{path}: {message}"
    rc, err = cli_in_process(capsys, "info", "--muscle-file", path)
    assert (rc, err) == (2, f"forearm-sim: error: {path}: {message}\n")


def test_a_bad_muscle_file_leaves_no_results(tmp_path, capsys):
    path = tmp_path / "muscle.toml"
    path.write_text("not toml at all", encoding="utf-8")
    out = tmp_path / "out"
    rc, err = cli_in_process(capsys, "isometric", "--preset", "slow", "--muscle-file", path,
                             "--out", out)  # fmt: skip
    assert rc == 2 and err.startswith(f"forearm-sim: error: {path}: not TOML: ")
    assert not out.exists()
    rc, err = cli_in_process(capsys, "info", "--muscle-file", tmp_path / "absent.toml")
    assert (rc, err) == (
        2,
        f"forearm-sim: error: {tmp_path / 'absent.toml'}: does not exist\n",
    )


@pytest.mark.parametrize(
    "args",
    [
        ["isometric", "--muscle", "ecrb", "--preset", "slow", "--out"],
        ["stimulate", "--muscle", "ecrb", "--out"],
        ["sensitivity", "--muscle", "fpl", "--out"],  # an ECRB file
        ["info", "--muscle", "ecrb"],
    ],
)
def test_muscle_and_muscle_file_of_another_muscle_exit_2(tmp_path, capsys, args):
    muscle, other, params = ("ecrb", "fpl", fpl()) if "ecrb" in args else ("fpl", "ecrb", ecrb())
    path = tmp_path / f"{other}.toml"
    write_muscle_file(path, params)
    out = tmp_path / "out"
    extra = [out] if args[-1] == "--out" else []
    rc, err = cli_in_process(capsys, *args, *extra, "--muscle-file", path)
    assert (rc, err) == (
        2,
        f"forearm-sim: error: --muscle {muscle} and --muscle-file {path} (which holds "
        f"{other}) differ; give one of them, or a muscle file of the --muscle\n",
    )
    assert not out.exists()


def test_a_muscle_file_of_another_model_exits_2_naming_the_option(tmp_path, capsys):
    path = tmp_path / "ecrb.toml"
    write_muscle_file(path, ecrb())
    out = tmp_path / "out"
    rc, err = cli_in_process(capsys, "inertia", "--load", "small", "--muscle-file", path,
                             "--out", out)  # fmt: skip
    assert (rc, err) == (
        2,
        f"forearm-sim: error: --muscle-file {str(path)!r} holds ecrb, which is not in the "
        "thumb model (its muscles: fpl)\n",
    )
    assert not (out / "summary.json").exists()
    rc, err = cli_in_process(
        capsys, "stretch", "--amplitude-deg", "3", "--duration-ms", "9", "--activation", "0.5",
        "--out", out,
    )  # fmt: skip
    assert (rc, err) == (
        2,
        "forearm-sim: error: give --muscle or --muscle-file (the muscle to stretch)\n",
    )


def test_the_dataclass_fields_are_the_files_parameters():
    fields = [f.name for f in dataclasses.fields(fpl()) if f.name not in ("name", "notes")]
    assert list(FIELDS) == fields
