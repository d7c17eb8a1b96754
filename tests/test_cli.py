"""The command line end to end, with real files."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import trimesh

from isfgrasp.cli import main
from isfgrasp.frames import matrix_from_quaternion_xyzw
from isfgrasp.io import read_grasps

SCHEMA = Path(__file__).resolve().parents[1] / "docs" / "grasps.schema.json"


@pytest.fixture
def part(tmp_path: Path) -> Path:
    """A capsule 18 mm thick, saved in millimetres."""
    mesh = trimesh.creation.capsule(height=30.0, radius=9.0, count=[24, 24])
    path = tmp_path / "capsule_mm.stl"
    mesh.export(path)
    return path


def test_plan_writes_grasps_file_and_picture(tmp_path: Path, part: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    out, png = tmp_path / "g.json", tmp_path / "g.png"
    code = main(["plan", str(part), "--gripper", "groove-r10", "--units", "mm",
                 "--samples", "20", "-o", str(out), "--image", str(png)])
    assert code == 0
    doc = read_grasps(out)
    assert doc["format"] == "isfgrasp.grasps/2"
    jsonschema.validate(doc, json.loads(SCHEMA.read_text()))
    assert doc["object"]["scale"] == 0.001
    assert doc["gripper"]["builtin"] == "groove-r10"
    assert doc["grasps"], capsys.readouterr().out
    g = doc["grasps"][0]
    for key in ("rank", "pose", "position", "quaternion_xyzw", "joints", "width",
                "fit_error_mm", "coverage", "collision_free", "cluster", "sample"):
        assert key in g
    pose = np.array(g["pose"])
    # the quaternion and position say the same as the matrix
    assert np.allclose(matrix_from_quaternion_xyzw(g["quaternion_xyzw"]), pose[:3, :3], atol=1e-9)
    assert np.allclose(g["position"], pose[:3, 3])
    assert g["quaternion_xyzw"][3] >= 0
    assert set(g["joints"]) == {"finger_joint"}
    assert abs(g["width"] - 2 * g["joints"]["finger_joint"]) < 1e-6
    # metres in the file: the capsule is 18 mm thick, so the jaw is about that wide
    assert 0.012 < g["width"] < 0.026
    # ranked: fingers covering the preferred fraction first, then by contact score
    pref = doc["config"]["preferred_coverage"]
    keys = [(min(e["coverage"].values()) < pref, e["contact_score_mm"]) for e in doc["grasps"]]
    assert keys == sorted(keys)
    assert all(e["hold_force_n"] is not None and e["hold_force_n"] <= 0.5 *
               doc["config"]["grip_force_n"] for e in doc["grasps"] if e["executable"])
    assert png.stat().st_size > 10_000
    assert "executable grasps written" in capsys.readouterr().out


def test_demo_runs_on_built_in_defaults(tmp_path: Path) -> None:
    out, png = tmp_path / "d.json", tmp_path / "d.png"
    assert main(["demo", "-o", str(out), "--image", str(png), "--samples", "12"]) == 0
    assert read_grasps(out)["grasps"] and png.exists()


def test_grippers_lists_built_ins(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["grippers"]) == 0
    assert "groove-r10" in capsys.readouterr().out.split()


@pytest.mark.parametrize(("args", "message"), [
    (["plan", "missing.stl", "--gripper", "flat"], "missing.stl"),
    (["plan", "{part}", "--gripper", "no-such-gripper"], "--gripper"),
    (["plan", "{part}", "--gripper", "{tmp}/absent.gripper.toml"], "absent.gripper.toml"),
    (["plan", "{nan}", "--gripper", "flat"], "NaN"),
    (["plan", "{empty}", "--gripper", "flat"], "empty"),
])
def test_bad_input_exits_2_with_a_clear_message_and_no_output(
        tmp_path: Path, part: Path, capsys: pytest.CaptureFixture[str], args: list[str],
        message: str) -> None:
    nan = tmp_path / "nan.xyz"
    nan.write_text("0 0 0\n0.01 0 0\nnan 0 0\n0 0.01 0\n")
    empty = tmp_path / "empty.xyz"
    empty.write_text("")
    out = tmp_path / "never.json"
    argv = [a.format(part=part, tmp=tmp_path, nan=nan, empty=empty) for a in args]
    assert main([*argv, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "error" in err and message.lower() in err.lower(), err
    assert not out.exists()


def test_wrong_units_get_a_warning(tmp_path: Path, part: Path,
                                   caplog: pytest.LogCaptureFixture,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "g.json"
    # in mm read as metres the capsule is 48 m across, over the size limit: the one-line
    # error carries the units hint
    assert main(["plan", str(part), "--gripper", "flat", "--samples", "1", "-o",
                 str(out)]) == 2
    assert "--units mm" in capsys.readouterr().err and not out.exists()
    # in cm read as metres it is 4.8 m across, under the limit: planned, with a warning
    cm = tmp_path / "capsule_cm.stl"
    trimesh.load(part).apply_scale(0.1).export(cm)
    with caplog.at_level("WARNING"):
        main(["plan", str(cm), "--gripper", "flat", "--samples", "1", "-o", str(out)])
    assert "--units cm" in caplog.text


def test_read_grasps_rejects_other_formats(tmp_path: Path) -> None:
    p = tmp_path / "x.json"
    p.write_text(json.dumps({"format": "something/2"}))
    from isfgrasp.errors import GraspFileError

    with pytest.raises(GraspFileError, match="format"):
        read_grasps(p)


def test_files_are_written_with_the_mode_open_would_give(tmp_path: Path) -> None:
    import os

    from isfgrasp.io import atomic_write_text

    mask = os.umask(0o022)
    os.umask(mask)
    p = atomic_write_text(tmp_path / "a.json", "{}")
    assert p.stat().st_mode & 0o777 == 0o666 & ~mask
    p.chmod(0o600)
    atomic_write_text(p, "{}")  # replacing a file keeps its mode
    assert p.stat().st_mode & 0o777 == 0o600


def test_objects_with_fewer_samples_than_a_fit_needs_exit_2_naming_the_file(
        tmp_path: Path, part: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # A fit keeps at most one pair per object sample (duplicates are dropped) and needs
    # FitConfig.min_pairs of them, so an object with fewer samples can never be grasped:
    # a 5-point cloud (points 10 mm apart, all kept at the 1.5 mm spacing), and the
    # capsule read in the wrong units (0.05 mm across: one sample).
    from isfgrasp.fitting import FitConfig

    five = tmp_path / "five.xyz"
    np.savetxt(five, np.random.default_rng(0).normal(size=(5, 3)) * 0.01)
    assert 5 < FitConfig().min_pairs
    out = tmp_path / "never.json"
    cases = [([str(five)], "five.xyz", "5"), ([str(part), "--scale", "1e-6"], part.name, "units")]
    for argv, name, hint in cases:
        assert main(["plan", *argv, "--gripper", "flat", "-o", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1].startswith("isfgrasp: error: ") and name in err[-1], err
        assert hint in err[-1], err
        assert not out.exists()


def test_camera_cloud_with_nan_pixels_names_the_camera_path_and_that_fix_works(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # isfgrasp's own camera writes organised clouds with NaN where no ray hit, as PCL
    # does; plain `plan` refuses them, and the fix it names must be one that works here
    import isfgrasp.camera as ic

    box = trimesh.creation.box(extents=[0.02, 0.03, 0.04])
    cam = ic.orbit_camera(target=(0, 0, 0), distance=0.15, elevation_deg=40, azimuth_deg=20,
                          width=160, height=120)
    pcd = tmp_path / "view.pcd"
    ic.write_view(pcd, ic.render_depth([box], cam))
    out = tmp_path / "g.json"
    assert main(["plan", str(pcd), "--gripper", "flat", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "view.pcd" in err[0] and "NaN" in err[0], err
    assert "--table none" in err[0], err
    assert not out.exists()
    assert main(["plan", str(pcd), "--gripper", "flat", "--table", "none", "--samples", "4",
                 "-o", str(out)]) == 0
    assert read_grasps(out)["format"].startswith("isfgrasp.grasps/")
