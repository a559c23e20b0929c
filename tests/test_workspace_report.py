"""``stewart-drake workspace``, ``trajectory`` and the margins of ``validate``: what they write
and print, against values computed here (closed forms, the inverse kinematics of the command)."""

import json
import math

import numpy as np
import pytest

from stewart_drake import cli
from stewart_drake.digital.commands import four_axis_command, trajectory
from stewart_drake.mechanism.geometry import PlatformGeometry
from stewart_drake.mechanism.kinematics import inverse_kinematics

G = PlatformGeometry()
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("workspace") / "four_axis"
    assert cli.main(["workspace", "four_axis", "--points", "21", "--out", str(out)]) == 0
    return out, json.loads((out / "workspace.json").read_text())


def test_workspace_writes_its_summary_and_maps(report):
    out, summary = report
    assert sorted(p.name for p in out.iterdir()) == sorted(["workspace.json", *summary["files"]])
    for name in summary["files"]:
        data = (out / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 20_000
    assert len(summary["translation_slices"]) == 5 and len(summary["orientation_slices"]) == 3
    assert summary["limits"]["force_limit_n"] == G.cylinder.effort_limit


def test_workspace_summary_heave_matches_the_closed_form(report):
    _, summary = report
    r = math.hypot(*(G.top_points[0, :2] - G.base_points[0, :2]))
    closed = [(math.sqrt(v**2 - r**2) - G.home_pose[2]) * 1e3 for v in G.stroke]
    np.testing.assert_allclose(summary["pure_heave_stroke_only_mm"]["computed"], closed, atol=0.1)
    z = summary["axis_ranges"]["z"]
    np.testing.assert_allclose([z["minus"], z["plus"]], closed, atol=1e-5)


def test_workspace_summary_has_the_layouts_mirror_symmetry(report):
    """Mirrored in the x-z plane, y, roll and yaw change sign: their ranges are symmetric;
    x and pitch need not be (and are not, by the stroke alone)."""
    _, summary = report
    for axis in ("y", "roll", "yaw"):
        r = summary["axis_ranges"][axis]
        assert r["minus"] == pytest.approx(-r["plus"], abs=1e-5)
    r = summary["axis_ranges_stroke_only"]["x"]
    assert abs(r["minus"] + r["plus"]) > 1.0
    home = summary["home"]
    assert home["condition_number"] == pytest.approx(16.45, abs=0.01)  # docs/paper.md
    assert home["condition_number_rotations_as_arc_length"] == pytest.approx(3.73, abs=0.01)
    assert summary["worst_condition_number"]["value"] >= home["condition_number"]
    assert 0 < summary["least_payload_kg"]["value"] < home["payload_kg"]


def test_wide_joints_give_the_stroke_workspace_and_a_rerun_replaces_it(tmp_path, capsys):
    out = tmp_path / "wide"
    wide = "geometry.cylinder.spherical_joint_limit_deg=60"
    assert cli.main(["workspace", "--set", wide, "--points", "11", "--out", str(out)]) == 0
    summary = json.loads((out / "workspace.json").read_text())
    for axis, r in summary["axis_ranges"].items():
        stroke = summary["axis_ranges_stroke_only"][axis]
        assert (r["minus"], r["plus"]) == pytest.approx((stroke["minus"], stroke["plus"]))
    assert "stroke" in summary["axis_ranges"]["roll"]["limited_by"]["plus"]
    # The same folder again (its own files): replaced, with the default joints.
    assert cli.main(["workspace", "--points", "11", "--out", str(out)]) == 0
    again = json.loads((out / "workspace.json").read_text())
    assert again["axis_ranges"]["roll"]["plus"] < summary["axis_ranges"]["roll"]["plus"] - 5
    # A folder holding a file of the user's: refused, the file kept.
    capsys.readouterr()
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    assert cli.main(["workspace", "--points", "11", "--out", str(tmp_path / "mine")]) == 2
    assert "notes.txt" in capsys.readouterr().err
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep"


def _four_axis_stroke_margins() -> np.ndarray:
    """Per leg, mm: the four-axis command (fade-in 1 s) every 3 ms over 5 s, here."""
    traj = trajectory(four_axis_command(1.0), G)
    t = np.append(np.arange(0, 5.0, 0.003), 5.0)
    l = inverse_kinematics(G, traj.evaluate(t)[0])
    return np.minimum(l - G.stroke[0], G.stroke[1] - l).min(axis=0) * 1e3


def test_validate_prints_the_commands_margins(capsys):
    assert cli.main(["validate", "four_axis"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if "stroke margin per leg" in x)
    printed = [float(v) for v in line.split(":")[1].split("(")[0].split()]
    np.testing.assert_allclose(printed, _four_axis_stroke_margins(), atol=0.06)
    for words in ("joint-angle margin", "force headroom", "largest cond(J)", "leg clearance"):
        assert words in out


def test_trajectory_previews_the_command(tmp_path, capsys):
    out = tmp_path / "preview"
    assert cli.main(["trajectory", "four_axis", "--plot", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| z (mm) |" in printed and "stroke margin per leg" in printed
    assert (out / "trajectory.png").read_bytes().startswith(PNG)
    preview = json.loads((out / "trajectory.json").read_text())
    z, roll = preview["axes"]["z"], preview["axes"]["roll"]
    # Heave 5 mm at 0.5 Hz after a 1 s fade-in: peak 5 mm, 2 pi 0.5 5 mm/s, (pi)^2 5 mm/s^2.
    assert z["max"] == pytest.approx(5.0, abs=1e-6) and z["min"] == pytest.approx(-5.0, abs=1e-6)
    assert z["peak_rate"] == pytest.approx(math.pi * 5.0, rel=1e-4)
    assert roll["max"] == pytest.approx(2.0, abs=1e-6)
    margins = preview["command_margins"]["stroke_margin_mm"]["per_leg"]
    np.testing.assert_allclose(margins, _four_axis_stroke_margins(), atol=1e-9)
    assert cli.main(["trajectory", "four_axis"]) == 0  # the table alone, nothing written
    assert "| yaw (deg) |" in capsys.readouterr().out
