"""Every bad input measured in issue 10 is refused with one of isfgrasp's own errors, naming
the file and the field; sizes are refused before allocation; fallbacks warn."""

from __future__ import annotations

import json
import logging
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh

import isfgrasp as ig
from fuzz_corpus import GRIPPER_TOML, URDF, _grasps_doc
from isfgrasp.cli import main
from isfgrasp.errors import GraspFileError, GripperFormatError, InputError, ObjectFormatError

ROOT = hasattr(os, "geteuid") and os.geteuid() == 0  # root reads and writes anything


@pytest.fixture(scope="module")
def groove() -> ig.Gripper:
    return ig.load_gripper(ig.builtin_gripper_path("groove-r10"))


def grasps_file(tmp_path: Path, **changes: Any) -> Path:
    doc = _grasps_doc()
    doc.update(changes)
    p = tmp_path / "g.json"
    p.write_text(json.dumps(doc))
    return p


# ------------------------------------------------------------------------- grasps files

@pytest.mark.parametrize(("grasps", "field"), [
    (None, "grasps"), (3, "grasps"), (["a"], "grasps[0]"),
    ([{"pose": [["a"] * 4] * 4, "joints": {}}], "grasps[0].pose"),
    ([{"pose": [[1, 2], [3]], "joints": {}}], "grasps[0].pose"),
    ([{"pose": {"a": 1}, "joints": {}}], "grasps[0].pose"),
    ([{"pose": np.eye(4).tolist(), "joints": {"j": "x"}}], "grasps[0].joints"),
])
def test_grasps_entries_of_the_wrong_type(tmp_path: Path, grasps: Any, field: str) -> None:
    p = grasps_file(tmp_path, grasps=grasps)
    with pytest.raises(GraspFileError) as e:
        ig.read_grasps(p)
    assert e.value.path == str(p) and e.value.field == field


@pytest.mark.parametrize("text", ["[" * 200_000 + "]" * 200_000,
                                  '{"format": "isfgrasp.grasps/1", "x": ' + "9" * 5000 + "}"])
def test_grasps_json_deeply_nested_or_with_a_huge_integer(tmp_path: Path, text: str) -> None:
    p = tmp_path / "g.json"
    p.write_text(text)
    with pytest.raises(GraspFileError, match="g.json"):
        ig.read_grasps(p)


def test_grasps_file_that_is_a_symlink_loop(tmp_path: Path) -> None:
    p = tmp_path / "loop.json"
    p.symlink_to(p)
    with pytest.raises(GraspFileError, match="symbolic link loop"):
        ig.read_grasps(p)


@pytest.mark.parametrize("value", ["a", [1], 3])
@pytest.mark.parametrize("key", ["object", "gripper"])
def test_simulate_object_or_gripper_of_the_wrong_type(key: str, value: Any) -> None:
    pytest.importorskip("mujoco")
    from isfgrasp.sim import simulate_grasps

    doc = _grasps_doc()
    doc[key] = value
    with pytest.raises(GraspFileError) as e:
        simulate_grasps(doc)
    assert e.value.field == key


def test_simulate_unknown_builtin_gripper_names_file_and_field(tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    from isfgrasp.sim import simulate_grasps

    p = grasps_file(tmp_path, gripper={"name": "x", "path": None, "builtin": "no-such"})
    with pytest.raises(GraspFileError) as e:
        simulate_grasps(p)
    assert e.value.path == str(p.resolve()) and e.value.field == "gripper.builtin"


# ------------------------------------------------------------------------------ objects

def test_object_names_too_long(tmp_path: Path) -> None:
    for p in (tmp_path / ("a" * 300 + ".stl"), Path("/" + "a/" * 2500 + "x.stl")):
        with pytest.raises(ObjectFormatError, match="too long"):
            ig.load_object(p)


@pytest.mark.skipif(ROOT, reason="root reads unreadable files")
def test_unreadable_cloud_and_folder(tmp_path: Path) -> None:
    p = tmp_path / "x.pcd"
    p.write_text("x")
    p.chmod(0)
    with pytest.raises(ObjectFormatError, match="not readable"):
        ig.load_object(p)


def test_empty_npy_and_npz_named_npy(tmp_path: Path) -> None:
    (tmp_path / "e.npy").write_bytes(b"")
    with pytest.raises(ObjectFormatError, match="NUMPY"):
        ig.load_object(tmp_path / "e.npy")
    np.savez(tmp_path / "z.npz", a=np.zeros((3, 3)))
    (tmp_path / "z.npz").rename(tmp_path / "z.npy")
    with pytest.raises(ObjectFormatError, match="npz"):
        ig.load_object(tmp_path / "z.npy")


def test_headers_that_claim_more_than_the_file_holds(tmp_path: Path) -> None:
    """A PCD COUNT of 10^9, a PLY with 10^9 faces, an .npy of (10^12, 3): refused from the
    header, before anything is allocated."""
    pcd = tmp_path / "c.pcd"
    pcd.write_text("VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1000000000 1 1\n"
                   "WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary\n")
    ply = tmp_path / "f.ply"
    ply.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                   "property float z\nelement face 1000000000\nproperty list uchar int "
                   "vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    npy = tmp_path / "h.npy"
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000, 3), }"
    header += " " * (117 - len(header)) + "\n"
    npy.write_bytes(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode())
    for path, field in ((pcd, "COUNT"), (ply, "element face"), (npy, "array")):
        with pytest.raises(ObjectFormatError) as e:
            ig.load_object(path)
        assert e.value.field == field and "limit" in str(e.value)


def test_open_and_flat_meshes_plan_with_a_mass_warning(tmp_path: Path, groove: ig.Gripper,
                                                       caplog: pytest.LogCaptureFixture) -> None:
    """A flat square (trimesh repairs its winding with networkx) and a single triangle:
    no volume, so 1 g, said in a warning."""
    square = trimesh.Trimesh([[0, 0, 0], [.03, 0, 0], [.03, .03, 0], [0, .03, 0]],
                             [[0, 1, 2], [0, 2, 3]])
    triangle = trimesh.Trimesh([[0, 0, 0], [.03, 0, 0], [0, .03, 0]], [[0, 1, 2]])
    for name, mesh in (("square.stl", square), ("tri.stl", triangle)):
        mesh.export(tmp_path / name)
        with caplog.at_level(logging.WARNING, logger="isfgrasp"):
            result = ig.Planner(groove, ig.PlanConfig(samples=2)).plan(
                ig.load_object(tmp_path / name))
        assert result.scene.mass == pytest.approx(1e-3)
        assert f"{name}: the mesh encloses no volume" in caplog.text


def test_open_mesh_is_weighed_as_its_hull_with_a_warning(caplog: pytest.LogCaptureFixture
                                                         ) -> None:
    from isfgrasp.hold import mass_properties

    box = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2])  # one side missing
    with caplog.at_level(logging.WARNING, logger="isfgrasp.hold"):
        m, _, _ = mass_properties(open_box, 1000.0, where="part.stl")
    assert m == pytest.approx(8e-6 * 1000.0)  # the hull: the 2 cm cube, 8 g
    assert "part.stl: the mesh is not closed, so it is weighed as its convex hull" in caplog.text


@pytest.mark.parametrize(("kwargs", "field"), [({"scale": 1e300}, "vertices"),
                                               ({"scale": 1e30}, "vertices")])
def test_huge_scale_is_refused_at_load(tmp_path: Path, kwargs: dict[str, float],
                                       field: str) -> None:
    trimesh.creation.box(extents=(1, 1, 1)).export(tmp_path / "b.stl")
    with pytest.raises(ObjectFormatError) as e:
        ig.load_object(tmp_path / "b.stl", **kwargs)
    assert e.value.field == field


def test_coordinates_near_1e308(groove: ig.Gripper) -> None:
    box = trimesh.creation.box(extents=(1, 1, 1))
    with pytest.raises(ObjectFormatError, match="limit"):
        ig.object_from_mesh(trimesh.Trimesh(box.vertices * 1e307, box.faces))


def test_sliver_1000_m_long_is_refused_by_size(tmp_path: Path, groove: ig.Gripper) -> None:
    sliver = trimesh.Trimesh([[0, 0, 0], [1000, 0, 0], [0, 0.001, 0]], [[0, 1, 2]])
    with pytest.raises(ObjectFormatError, match="1e\\+03 m across; the limit is 5 m"):
        ig.Planner(groove, ig.PlanConfig(samples=2)).prepare(ig.object_from_mesh(sliver))


# ----------------------------------------------------------------------------- settings

@pytest.mark.parametrize(("changes", "field"), [
    ({"seed": -1}, "PlanConfig.seed"), ({"orientation_candidates": 0},
                                        "PlanConfig.orientation_candidates"),
    ({"orientation_candidates": -1}, "PlanConfig.orientation_candidates"),
    ({"samples": 10**9}, "PlanConfig.samples"), ({"density": float("inf")},
                                                 "PlanConfig.density"),
    ({"samples": True}, "PlanConfig.samples"), ({"rank_by": "x"}, "PlanConfig.rank_by"),
])
def test_settings_out_of_range(changes: dict[str, Any], field: str) -> None:
    with pytest.raises(InputError) as e:
        ig.PlanConfig(**changes).validate()
    assert e.value.field == field


# ----------------------------------------------------------------------------- grippers

def gripper_files(tmp_path: Path, urdf: str = URDF, toml: str = GRIPPER_TOML) -> Path:
    (tmp_path / "fuzzgrip.urdf").write_text(urdf)
    p = tmp_path / "g.gripper.toml"
    p.write_text(toml)
    return p


BOX = '<box size="0.004 0.01 0.02"/>'


@pytest.mark.parametrize(("urdf", "match"), [
    (URDF.replace(BOX, '<sphere radius="1e6"/>', 1), "limit"),
    (URDF.replace(BOX, '<mesh filename="m.stl" scale="1e30 1e30 1e30"/>', 1), "1e30"),
    (URDF.replace('<?xml version="1.0"?>', '<?xml version="1.0" encoding="klingon"?>'),
     "cannot parse the XML"),
    (URDF.replace('<link name="left"><collision><origin xyz="0 0 0.03" rpy="0 0 0"/>\n'
                  f'    <geometry>{BOX}</geometry></collision></link>', '<link name="left"/>'),
     "has no <collision> or <visual> geometry"),
])
def test_bad_gripper_geometry_and_xml(tmp_path: Path, urdf: str, match: str) -> None:
    assert urdf != URDF
    trimesh.creation.box(extents=(0.004, 0.01, 0.02)).export(tmp_path / "m.stl")
    with pytest.raises(GripperFormatError, match=match):
        ig.load_gripper(gripper_files(tmp_path, urdf=urdf))


def test_finger_mesh_at_1e30(tmp_path: Path) -> None:
    far = trimesh.creation.box(extents=(0.004, 0.01, 0.02))
    far.apply_translation((1e30, 0, 0))
    far.export(tmp_path / "far.stl")
    urdf = URDF.replace(BOX, '<mesh filename="far.stl"/>', 1)
    with pytest.raises(GripperFormatError, match="limit is 2 m"):
        ig.load_gripper(gripper_files(tmp_path, urdf=urdf))


@pytest.mark.parametrize(("toml", "match"), [
    ("a = " + "[" * 100_000 + "]" * 100_000, "nested too deeply"),
    (GRIPPER_TOML.replace("initial = [0.005]", 'initial = ["a"]'), "initial"),
])
def test_bad_gripper_toml(tmp_path: Path, toml: str, match: str) -> None:
    with pytest.raises(GripperFormatError, match=match):
        ig.load_gripper(gripper_files(tmp_path, toml=toml))


def test_contact_patch_of_100_square_metres(tmp_path: Path) -> None:
    patch = trimesh.Trimesh([[0.002, -5, -5], [0.002, 5, -5], [0.002, 5, 5], [0.002, -5, 5]],
                            [[0, 1, 2], [0, 2, 3]])
    patch.export(tmp_path / "patch.stl")
    toml = GRIPPER_TOML.replace(
        "contact_faces = { normal = [1.0, 0.0, 0.0], max_angle_deg = 10.0 }",
        'contact_mesh = "patch.stl"', 1)
    with pytest.raises(GripperFormatError, match="limit"):
        ig.load_gripper(gripper_files(tmp_path, toml=toml))


# ------------------------------------------------------------------------ command line

@pytest.fixture
def box_stl(tmp_path: Path) -> Path:
    p = tmp_path / "box.stl"
    trimesh.creation.box(extents=(0.02, 0.02, 0.05)).export(p)
    return p


def test_cli_part_in_mm_read_as_metres_is_one_line(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str],
                                                   caplog: pytest.LogCaptureFixture) -> None:
    # 30 x 20 x 10 mm written in millimetres: read as metres it is 30 m across, over the
    # size limit; the error carries the units hint, and no warning repeats it
    p = tmp_path / "box_mm.stl"
    trimesh.creation.box(extents=(30.0, 20.0, 10.0)).export(p)
    out = tmp_path / "g.json"
    code = main(["plan", str(p), "--gripper", "flat", "-o", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and not out.exists()
    assert len(err) == 1 and "30 m across" in err[0] and "--units mm" in err[0], err
    warned = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert not warned, [r.getMessage() for r in warned]


def test_cli_bad_output_paths_exit_2_before_any_work(tmp_path: Path, box_stl: Path,
                                                     capsys: pytest.CaptureFixture[str]
                                                     ) -> None:
    folder = tmp_path / "folder"
    folder.mkdir()
    for extra, needle in ((["-o", str(folder)], "directory"),
                          (["-o", str(box_stl / "x.json")], "not a folder"),
                          (["-o", "/proc/x.json"], "/proc"),
                          (["--image", str(folder)], "directory"),
                          (["-o", str(tmp_path / "s.png"), "--image", str(tmp_path / "s.png")],
                           "same file"),
                          (["--image", str(tmp_path / "best.jpg")], "name it best.png")):
        code = main(["plan", str(box_stl), "--gripper", "no-such-gripper", *extra])
        err = capsys.readouterr().err
        assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    with pytest.raises(SystemExit) as e:
        main(["plan", str(box_stl), "--gripper", "flat", "-o", ""])
    assert e.value.code == 2 and "empty" in capsys.readouterr().err


@pytest.mark.skipif(ROOT, reason="root writes into read-only folders")
def test_cli_read_only_folder(tmp_path: Path, box_stl: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    assert main(["plan", str(box_stl), "--gripper", "flat", "-o", str(ro / "g.json")]) == 2
    assert "not writable" in capsys.readouterr().err


def test_cli_seed_minus_one_and_newline_in_a_name(tmp_path: Path, box_stl: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "g.json"
    assert main(["plan", str(box_stl), "--gripper", "flat", "--seed", "-1", "-o", str(out)]) == 2
    assert "PlanConfig.seed" in capsys.readouterr().err
    weird = tmp_path / "a\nb.stl"
    assert main(["plan", str(weird), "--gripper", "flat", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "a\\nb.stl" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_cli_internal_error_exits_1_with_one_line_and_a_log(
        tmp_path: Path, box_stl: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """A bug (here: the planner raising ZeroDivisionError) is exit 1, one line, and the
    traceback in a log file under $ISFGRASP_CACHE/logs."""
    from isfgrasp import planner

    def broken(self: object, obj: object) -> None:
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(planner.Planner, "prepare", broken)
    monkeypatch.setenv("ISFGRASP_CACHE", str(tmp_path / "cache"))
    assert main(["plan", str(box_stl), "--gripper", "flat", "-o", str(tmp_path / "g.json")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error: ZeroDivisionError: a bug" in err[0]
    log = Path(err[0].split("full log: ")[1].split(";")[0])
    assert log.parent == tmp_path / "cache" / "logs"
    assert "Traceback" in log.read_text() and "broken" in log.read_text()


def test_cli_version_and_verbosity_after_the_subcommand(capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"isfgrasp {ig.__version__}"
    assert main(["grippers", "-v"]) == 0 and main(["grippers", "-q"]) == 0


def test_simulate_image_dir_does_not_clobber_the_report(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    report = tmp_path / "simreport.json"
    report.write_text("an earlier report")
    folder = tmp_path / "pictures"
    folder.mkdir()
    grasps = grasps_file(tmp_path)
    assert main(["simulate", str(grasps), "-o", str(report), "--image", str(folder)]) == 2
    assert report.read_text() == "an earlier report"
    assert "--image" in capsys.readouterr().err


def test_simulate_lets_a_code_error_surface(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """An exception inside the lift test is not reported as a grasp that fails to hold."""
    pytest.importorskip("mujoco")
    pytest.importorskip("coacd")
    from isfgrasp.sim import simulate as sim_module

    def broken(*args: object, **kwargs: object) -> None:
        raise ZeroDivisionError("a bug in the simulator")

    monkeypatch.setattr(sim_module, "lift_test", broken)
    trimesh.creation.box(extents=(0.02, 0.02, 0.05)).export(tmp_path / "box.stl")
    with pytest.raises(ZeroDivisionError):
        sim_module.simulate_grasps(grasps_file(tmp_path), margin=False,
                                   cache=str(tmp_path / "cache"))
