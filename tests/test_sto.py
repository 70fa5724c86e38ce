"""Time series as OpenSim storage files, read back by OpenSim itself where installed."""

import importlib.util

import numpy as np
import pytest
from numpy.testing import assert_allclose

from forearm_sim.io.output import write_sto

COLUMNS = {
    "time_s": np.array([0.0, 0.0005, 0.001]),
    "fpl_force_N": np.array([1.5, 2.5, 3.25]),
    "ip_angle_rad": np.array([0.52, 0.53, 0.54]),
}


def test_sto_header_and_rows(tmp_path):
    path = tmp_path / "run.sto"
    write_sto(path, COLUMNS, name="isometric_fast")
    lines = path.read_text().splitlines()
    assert lines[:6] == [
        "isometric_fast", "version=1", "nRows=3", "nColumns=3", "inDegrees=no", "endheader",
    ]  # fmt: skip
    assert lines[6].split("\t") == ["time", "fpl_force_N", "ip_angle_rad"]
    assert [float(v) for v in lines[8].split("\t")] == [0.0005, 2.5, 0.53]


def test_sto_refuses_non_finite_and_missing_time(tmp_path):
    with pytest.raises(ValueError, match="non-finite"):
        write_sto(tmp_path / "x.sto", {**COLUMNS, "bad": np.array([1.0, np.nan, 2.0])}, name="x")
    with pytest.raises(ValueError, match="needs a time_s column"):
        write_sto(tmp_path / "x.sto", {"fpl_force_N": np.ones(3)}, name="x")


@pytest.mark.skipif(
    importlib.util.find_spec("opensim") is None,
    reason="the opensim package (PyPI 'opensim') is not installed; install it to check "
    "that OpenSim reads our .sto files",
)
def test_opensim_reads_our_sto(tmp_path):
    import opensim

    path = tmp_path / "run.sto"
    write_sto(path, COLUMNS, name="isometric_fast")
    table = opensim.TimeSeriesTable(str(path))
    assert list(table.getColumnLabels()) == ["fpl_force_N", "ip_angle_rad"]
    assert_allclose([table.getIndependentColumn()[i] for i in range(3)], COLUMNS["time_s"])
    assert_allclose(table.getMatrix().to_numpy()[:, 0], COLUMNS["fpl_force_N"])
    assert table.getTableMetaDataAsString("inDegrees") == "no"


def test_cli_writes_sto_beside_csv_on_request(tmp_path):
    from conftest import run_cli

    out = tmp_path / "iso"
    proc = run_cli("isometric", "--preset", "fast", "--format", "csv,sto", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    csv_header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    sto = (out / "timeseries.sto").read_text().splitlines()
    assert sto[:2] == ["isometric_fast", "version=1"] and sto[4] == "inDegrees=no"
    assert sto[6].split("\t") == ["time", *csv_header[1:]]
    n_rows = int(sto[2].split("=")[1])
    assert n_rows == len((out / "timeseries.csv").read_text().splitlines()) - 1
    bad = run_cli("isometric", "--preset", "fast", "--format", "csv,xls", "--out", str(out))
    assert bad.returncode == 2 and "formats are csv and sto" in bad.stderr
