"""Self-describing logs: every logged signal is described, column by column, with its unit
(stewart_drake/experiments/signals.py); a run stores that description (signals.json); the
loader returns named columns; ``stewart-drake export`` writes CSV (a header naming every
column with its unit), Parquet and MCAP that read back to the logged numbers; a run written
before runs described their signals exports by the same table, with a note."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest

from stewart_drake import cli
from stewart_drake.digital.commands import trajectory
from stewart_drake.digital.supervisor import describe_status
from stewart_drake.experiments.closed_loop import build_closed_loop
from stewart_drake.experiments.export import OLD_RUN_NOTE, export_run, load_run
from stewart_drake.experiments.results import foreign_entries
from stewart_drake.experiments.runner import run_scenario
from stewart_drake.experiments.scenarios import dump_scenario, load_paper_scenario
from stewart_drake.experiments.signals import (
    CONTROLLER_SPACES,
    SIGNALS,
    SLIDING_VARIABLE,
    signal_table,
)
from stewart_drake.experiments.wiring import LOGGED
from stewart_drake.framework.errors import ConfigurationError
from stewart_drake.mechanism.geometry import AXES

HEADER_CELL = re.compile(r"^[A-Za-z0-9_.\[\]]+ \[[^\[\]]+\]$")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A 0.3 s run of the four-axis command (inside its fade-in: every reference block
    moves) under RNTC."""
    scenario = load_paper_scenario("four_axis")
    scenario.duration, scenario.logging.metrics_start = 0.3, 0.1
    out = tmp_path_factory.mktemp("export") / "run"
    result = run_scenario(scenario, out)
    assert result.status == "completed"
    return out


def old_format_copy(run_dir, folder):
    """The run as the save of runs before signals.json wrote it: the same logs, summary
    and scenario, no description."""
    shutil.copytree(run_dir, folder)
    (folder / "signals.json").unlink()
    summary = json.loads((folder / "summary.json").read_text())
    summary["files"] = ["logs.npz", "scenario.yaml", "summary.json"]
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder


# ------------------------------------------------------------------------------------------
# The table
# ------------------------------------------------------------------------------------------
def test_every_logged_signal_is_described_at_its_logged_width():
    loop = build_closed_loop(load_paper_scenario("four_axis"))
    widths = {name: stop - start for name, (start, stop) in loop.log_columns.items()}
    assert set(SIGNALS) | {"sliding_variable"} == set(LOGGED) == set(widths)
    for kind in (*CONTROLLER_SPACES, "MyOwnLaw"):
        table = signal_table(kind)
        assert {name: table[name].width for name in LOGGED} == widths, kind
    for variant in SLIDING_VARIABLE.values():
        assert variant.width == widths["sliding_variable"]
    names = [c.name for s in signal_table("RNTC").values() for c in s.columns]
    assert len(names) == len(set(names)) == sum(widths.values())  # every column once
    units = [c.unit for s in SIGNALS.values() for c in s.columns]
    assert all(units) and not any("," in u or "[" in u for u in units)  # a CSV header cell


def test_units_follow_the_pose_convention_and_the_legs():
    pose = SIGNALS["pose"].columns
    assert [c.name for c in pose] == [f"pose.{a}" for a in AXES]
    assert [c.unit for c in pose] == ["m"] * 3 + ["rad"] * 3
    assert [c.unit for c in SIGNALS["qddot_hat"].columns] == ["m/s^2"] * 3 + ["rad/s^2"] * 3
    assert SIGNALS["force"].columns[3].name == "force.leg3"
    assert {c.unit for c in SIGNALS["force"].columns} == {"N"}
    reference = [c.name for c in SIGNALS["reference"].columns]
    assert reference[:6] == [f"q_d.{a}" for a in AXES]
    assert reference[6:12] == [f"qdot_d.{a}" for a in AXES]
    assert reference[12:] == [f"qddot_d.{a}" for a in AXES]
    assert signal_table("PID")["sliding_variable"].columns[0].unit == "m/s"
    assert signal_table("RNTC")["sliding_variable"].columns[5].unit == "rad/s"


def test_the_supervisor_columns_decode_as_the_supervisor_does():
    """The enumerations stored with the run name each code as describe_status does."""
    state, code, leg, when = SIGNALS["supervisor_status"].columns
    for row in ([0, 0, -1, -1.0], [4, 3, 2, 1.25], [5, len(code.levels) - 1, -1, 0.5]):
        decoded = describe_status(np.array(row, dtype=float))
        assert state.levels[row[0]] == decoded["state"]
        assert code.levels[row[1]] == decoded["fault"]
        assert (leg.name, when.unit) == ("supervisor_status.fault_leg", "s")


# ------------------------------------------------------------------------------------------
# A run describes itself; the loader
# ------------------------------------------------------------------------------------------
def test_a_run_stores_its_description_and_the_loader_names_the_columns(run_dir):
    stored = json.loads((run_dir / "signals.json").read_text())
    with np.load(run_dir / "logs.npz") as logs:
        assert set(stored["signals"]) == set(logs.files) - {"time"}
        for name, entry in stored["signals"].items():
            assert len(entry["columns"]) == logs[name].shape[1], name
    assert "signals.json" in json.loads((run_dir / "summary.json").read_text())["files"]
    run = load_run(run_dir)
    assert run.note is None and stored["controller"] == "RNTC"
    assert run.units["pose.z"] == "m" and run.units["force.leg3"] == "N"
    assert run.units["time"] == "s"
    with np.load(run_dir / "logs.npz") as logs:
        np.testing.assert_array_equal(run.columns["force.leg3"], logs["force"][:, 3])
        np.testing.assert_array_equal(run.columns["pose.roll"], logs["pose"][:, 3])
        np.testing.assert_array_equal(run.signal("gyro"), logs["gyro"])


def test_the_reference_columns_are_the_commands_pose_rate_and_acceleration(run_dir):
    """Independent of the log's layout: the command evaluated at each logged time."""
    run = load_run(run_dir)
    scenario = load_paper_scenario("four_axis")
    command = trajectory(scenario.command, scenario.geometry)
    expected = [command.evaluate(t) for t in run.time]
    for block, prefix in enumerate(("q_d", "qdot_d", "qddot_d")):
        values = np.array([e[block] for e in expected])
        assert np.ptp(values[:, 3:], axis=0).min() > 0  # each rotation moves
        for i, axis in enumerate(AXES):
            np.testing.assert_allclose(
                run.columns[f"{prefix}.{axis}"], values[:, i], rtol=0, atol=1e-12
            )


# ------------------------------------------------------------------------------------------
# Export
# ------------------------------------------------------------------------------------------
def test_csv_header_names_every_column_with_its_unit_and_reads_back_exactly(
    run_dir, tmp_path, capsys
):
    out = tmp_path / "run.csv"
    assert cli.main(["export", str(run_dir), "--format", "csv", "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    header = out.read_text().splitlines()[0].split(",")
    assert header[0] == "time [s]" and "pose.x [m]" in header and "force.leg3 [N]" in header
    assert "qddot_d.yaw [rad/s^2]" in header and "supervisor_status.fault_time [s]" in header
    assert all(HEADER_CELL.match(cell) for cell in header), header
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    with np.load(run_dir / "logs.npz") as logs:
        width = 1 + sum(logs[k].shape[1] for k in logs.files if k != "time")
        assert len(header) == data.shape[1] == width
        np.testing.assert_array_equal(data[:, 0], logs["time"])
        column = header.index("force.leg3 [N]")
        np.testing.assert_array_equal(data[:, column], logs["force"][:, 3])
        column = header.index("qdot_hat.pitch [rad/s]")
        np.testing.assert_array_equal(data[:, column], logs["qdot_hat"][:, 4])


def test_parquet_keeps_units_in_the_field_metadata(run_dir, tmp_path):
    target, run = export_run(run_dir, "parquet", tmp_path / "run.parquet")
    table = pq.read_table(target)
    assert table.column_names == list(run.columns)
    field = table.schema.field("closure_gap.leg2")
    assert field.metadata[b"unit"] == b"m"
    levels = table.schema.field("supervisor_status.state").metadata[b"levels"]
    assert json.loads(levels)[0] == "normal"
    assert "pose" in json.loads(table.schema.metadata[b"stewart_drake.signals"])["signals"]
    with np.load(run_dir / "logs.npz") as logs:
        np.testing.assert_array_equal(table.column("q_hat.yaw").to_numpy(), logs["q_hat"][:, 5])


def test_mcap_has_one_json_channel_per_signal_at_the_logged_times(run_dir, tmp_path):
    from mcap.reader import make_reader

    target, run = export_run(run_dir, "mcap", tmp_path / "run.mcap")
    with open(target, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {f"/{name}" for name in LOGGED}
        assert {c.message_encoding for c in topics.values()} == {"json"}
        assert summary.statistics.message_count == len(LOGGED) * len(run.time)
        messages = list(reader.iter_messages(topics=["/reference", "/force"]))
    k = len(run.time) // 2
    (schema, _, message) = next(
        m for m in messages if m[1].topic == "/reference" and m[2].sequence == k
    )
    assert message.log_time == round(run.time[k] * 1e9)
    decoded = json.loads(message.data)
    assert decoded["qdot_d"]["roll"] == run.columns["qdot_d.roll"][k]
    described = json.loads(schema.data)["properties"]["qddot_d"]["properties"]["z"]
    assert described["description"].endswith("[m/s^2]")
    (_, _, force) = next(m for m in messages if m[1].topic == "/force" and m[2].sequence == k)
    assert json.loads(force.data)["leg3"] == run.columns["force.leg3"][k]


def test_an_export_into_the_run_folder_stays_part_of_the_run(run_dir, tmp_path):
    folder = shutil.copytree(run_dir, tmp_path / "run")
    target, _ = export_run(folder, "csv")
    assert target == folder / "logs.csv" and target.stat().st_size > 0
    assert foreign_entries(folder) == []  # a later run into the folder is accepted
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no temporary, no lock


# ------------------------------------------------------------------------------------------
# Runs of the earlier format, and bad input
# ------------------------------------------------------------------------------------------
def test_a_run_without_signals_json_exports_by_the_table_with_a_note(run_dir, tmp_path, capsys):
    old = old_format_copy(run_dir, tmp_path / "old")
    out = tmp_path / "old.csv"
    assert cli.main(["export", str(old), "--out", str(out)]) == 0
    assert "before runs described their signals" in capsys.readouterr().err
    new = tmp_path / "new.csv"
    assert cli.main(["export", str(run_dir), "--out", str(new)]) == 0
    assert out.read_text() == new.read_text()  # the same names and units, the same numbers
    assert load_run(old).note == OLD_RUN_NOTE


def test_an_old_signal_of_another_width_gets_neutral_names_and_is_named_in_the_note(tmp_path):
    folder = tmp_path / "older"
    folder.mkdir()
    time = np.arange(5) * 0.003
    np.savez_compressed(
        folder / "logs.npz",
        time=time,
        pose=np.ones((5, 6)),
        fk_status=np.zeros((5, 2)),  # an older layout: two columns
        spare=np.zeros((5, 1)),  # a signal this version does not log
    )
    (folder / "summary.json").write_text(json.dumps({"status": "completed", "controller": "PID"}))
    (folder / "scenario.yaml").write_text(dump_scenario(load_paper_scenario("four_axis")))
    target, run = export_run(folder, "csv")
    header = target.read_text().splitlines()[0].split(",")
    pose = [f"pose.{a} [{u}]" for a, u in zip(AXES, ["m"] * 3 + ["rad"] * 3)]
    assert header == ["time [s]", *pose, "fk_status.0 [?]", "fk_status.1 [?]", "spare.0 [?]"]
    assert "fk_status, spare" in run.note


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda d: None, "allowed a run's folder"),
        (lambda d: (d / "logs.npz").write_bytes(b"not a zip"), "cannot be read"),
        (
            lambda d: np.savez(d / "logs.npz", time=np.zeros(3), pose=np.zeros((2, 6))),
            "one row per time",
        ),
        (
            lambda d: (
                np.savez(d / "logs.npz", time=np.zeros(3), pose=np.zeros((3, 6))),
                (d / "signals.json").write_text(
                    json.dumps({"format": "stewart_drake.signals/1", "signals": {}})
                ),
            ),
            "describing the logged signals",
        ),
    ],
)
def test_a_folder_that_is_not_a_run_is_refused_in_one_line(tmp_path, capsys, make, words):
    folder = tmp_path / "x"
    folder.mkdir()
    make(folder)
    with pytest.raises(ConfigurationError, match=words):
        load_run(folder)
    assert cli.main(["export", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err
    assert sorted(p.name for p in folder.iterdir() if p.name.startswith("logs.c")) == []


def test_an_unknown_format_is_refused_before_anything_is_written(run_dir, tmp_path, capsys):
    assert (
        cli.main(["export", str(run_dir), "--format", "xlsx", "--out", str(tmp_path / "a")]) == 2
    )
    assert (
        "--format = 'xlsx' is invalid: allowed one of csv, parquet, mcap"
        in capsys.readouterr().err
    )
    assert list(tmp_path.iterdir()) == []
