"""The robot cell in MuJoCo (``isfgrasp.sim.cell``, ``posed``, ``pick``): parts resting on a
table, grasps executed from a pre-grasp, sequential picking.

Truth used: a 20 x 40 x 30 mm box (x, y, z) lying on its 20 x 40 face rests with its centre
15 mm above the table; the built-in ``flat`` jaw (pads 30 mm below the palm along its
approach axis, ``finger_joint`` = half the jaw width) holds it from above with the palm at
15 + 30 = 45 mm and ``finger_joint`` 10.25 mm (0.25 mm clearance per finger); its
fingertips then reach 5 mm above the table, so a palm 20 mm lower drives them 15 mm
through it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from isfgrasp.errors import InputError
from isfgrasp.frames import invert_pose, make_pose

mujoco = pytest.importorskip("mujoco")

from isfgrasp.builtin import builtin_gripper_path  # noqa: E402
from isfgrasp.gripper import Gripper, load_gripper  # noqa: E402
from isfgrasp.sim.cell import (  # noqa: E402
    CellModel,
    CellSim,
    CellSimConfig,
    ExecGrasp,
    build_cell_model,
    check_pose,
    pose_change,
    table_frame,
)

BOX = (0.020, 0.040, 0.030)
DOWN = np.diag([1.0, -1.0, -1.0])  # gripper approach (+z of the base) pointing down


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("cell-cache") / "coacd"


@pytest.fixture(scope="module")
def flat(cache: Path) -> Gripper:
    return load_gripper(builtin_gripper_path("flat", cache_dir=cache.parent / "grippers"))


def box() -> trimesh.Trimesh:
    return trimesh.creation.box(BOX)


@pytest.fixture(scope="module")
def two_boxes(flat: Gripper, cache: Path) -> CellModel:
    return build_cell_model(flat, [box(), box()], cache=str(cache))


def top_grasp(x: float = 0.0, palm_z: float = 0.045, q: float = 0.01025,
              pregrasp: float = 0.05) -> ExecGrasp:
    T = make_pose(DOWN, [x, 0.0, palm_z])
    pre = make_pose(DOWN, [x, 0.0, palm_z + pregrasp])
    return ExecGrasp(T, np.array([q]), pre, np.array([q + 0.003]))


def resting(x: float) -> np.ndarray:
    return make_pose(translation=[x, 0.0, BOX[2] / 2])


def fresh(cm: CellModel, *poses: np.ndarray) -> CellSim:
    sim = CellSim(cm)
    for i, T in enumerate(poses):
        sim.set_part_pose(i, T)
    for i in range(len(poses), len(cm.part_body)):
        sim.remove_part(i)
    return sim


def test_table_frame_maps_the_plane_to_z0() -> None:
    n = np.array([0.0, -math.sin(math.radians(20)), math.cos(math.radians(20))])
    p0 = np.array([0.1, 0.2, 0.3])
    plane = np.r_[n, -n @ p0]
    W2T = table_frame(plane)
    on = p0 + 0.05 * np.cross(n, [1.0, 0.0, 0.0])  # another point of the plane
    for p in (p0, on):
        assert abs((W2T @ np.r_[p, 1.0])[2]) < 1e-12
    assert np.allclose(W2T[:3, :3] @ n, [0.0, 0.0, 1.0])
    assert abs((W2T @ np.r_[p0 + 0.01 * n, 1.0])[2] - 0.01) < 1e-12


def test_bad_poses_and_planes_name_the_field() -> None:
    from isfgrasp.sim.cell import check_plane

    with pytest.raises(InputError, match="pose.json: pose: .*not rigid"):
        check_pose(np.diag([2.0, 1.0, 1.0, 1.0]), path="pose.json")
    with pytest.raises(InputError, match="non-finite"):
        check_pose([[math.nan, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    with pytest.raises(InputError, match="4 rows of 4"):
        check_pose([[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    with pytest.raises(InputError, match="scene.table: .*unit length"):
        check_plane([0.0, 0.0, 2.0, 0.0])


def test_a_resting_part_stays_and_a_tilted_one_is_reported(two_boxes: CellModel) -> None:
    sim = fresh(two_boxes, resting(0.0))
    _, mm, deg = sim.rest_check()
    assert mm < 1.0 and deg < 2.0
    assert pose_change(sim.part_pose(0), resting(0.0))[0] < 1.0
    tilted = make_pose(trimesh.transformations.rotation_matrix(math.radians(30), [1, 0, 0])[:3, :3],
                       [0.0, 0.0, 0.03])  # on an edge: it falls over
    sim = fresh(two_boxes, tilted)
    _, mm, deg = sim.rest_check()
    assert deg > 2.0


def test_a_top_grasp_lifts_the_box_10_cm(two_boxes: CellModel) -> None:
    sim = fresh(two_boxes, resting(0.0))
    r = sim.execute(top_grasp())
    assert r.success and r.kind == "ok" and r.picked == 0 and r.lifted == (0,), r
    assert abs(sim.part_pose(0)[2, 3] - (BOX[2] / 2 + 0.10)) < 0.005  # came up 10 cm
    assert r.moved_before_contact[0] < 1.0 and r.slip_mm < 1.0


def test_a_grasp_through_the_table_is_a_collision_on_approach(two_boxes: CellModel) -> None:
    sim = fresh(two_boxes, resting(0.0))
    r = sim.execute(top_grasp(palm_z=0.025))
    assert not r.success and r.kind == "approach_collision" and "table" in r.reason
    assert pose_change(sim.part_pose(0), resting(0.0))[0] < 1.0  # stopped before pushing


def test_a_grasp_above_the_part_closes_on_nothing(two_boxes: CellModel) -> None:
    sim = fresh(two_boxes, resting(0.0))
    r = sim.execute(top_grasp(palm_z=0.075))  # pads 0-16 mm above the box's top
    assert r.kind == "closed_on_nothing" and r.picked is None


def test_pushing_a_part_on_the_way_in_is_reported(two_boxes: CellModel) -> None:
    # the hand comes in sideways at the box's height: a finger pushes the box along x
    sim = fresh(two_boxes, resting(0.0))
    g = top_grasp()
    side = make_pose(DOWN, [-0.06, 0.0, 0.045])
    r = sim.execute(ExecGrasp(g.gripper2table, g.joints, side, g.open_joints))
    assert r.kind == "approach_collision" and "pushed part 0" in r.reason, r
    assert 1.0 < r.moved_before_contact[0] < 10.0  # stopped as soon as it moved 1 mm


def test_a_push_within_the_limit_goes_on_and_is_noted(two_boxes: CellModel) -> None:
    # the same sideways approach, with a push limit it does not reach: the grasp goes on
    # (the box ends up elsewhere) and the result says the hand pushed it
    sim = fresh(two_boxes, resting(0.0))
    sim.cell = CellSimConfig(max_push_mm=500.0, max_push_deg=180.0)
    g = top_grasp()
    side = make_pose(DOWN, [-0.06, 0.0, 0.045])
    r = sim.execute(ExecGrasp(g.gripper2table, g.joints, side, g.open_joints))
    assert r.kind != "approach_collision", r
    assert r.moved_before_contact[0] > 5.0
    assert len(r.notes) == 1 and "pushed by the hand" in r.notes[0]


def test_a_pregrasp_inside_a_neighbour_is_a_collision(two_boxes: CellModel) -> None:
    sim = fresh(two_boxes, resting(0.0), resting(0.06))
    g = top_grasp()
    turned = DOWN @ trimesh.transformations.rotation_matrix(math.pi / 2, [0, 0, 1])[:3, :3]
    inside = make_pose(turned, [0.06, 0.0, 0.045])  # the fingers in the other box
    r = sim.execute(ExecGrasp(g.gripper2table, g.joints, inside, g.open_joints))
    assert r.kind == "pregrasp_collision" and "part 1" in r.reason, r


def test_two_thin_boxes_side_by_side_come_up_together(flat: Gripper, cache: Path) -> None:
    thin = trimesh.creation.box([0.010, 0.040, 0.030])  # two of them span 20.2 mm
    cm = build_cell_model(flat, [thin, thin], cache=str(cache))
    sim = fresh(cm, resting(-0.0051), resting(0.0051))
    r = sim.execute(top_grasp(q=0.01035))
    assert r.kind == "lifted_several" and set(r.lifted) == {0, 1}, r
    assert r.reason.startswith("lifted 2 parts")


# --------------------------------------------------- simulate grasps.json --object-pose


def tilted_table() -> tuple[np.ndarray, np.ndarray]:
    """``(plane, table2world)``: a table tilted 20 degrees about x through (0.1, 0.2, 0.3),
    its own frame built here (not by table_frame)."""
    R = trimesh.transformations.rotation_matrix(math.radians(20), [1, 0, 0])[:3, :3]
    R = R @ trimesh.transformations.rotation_matrix(0.7, [0, 0, 1])[:3, :3]
    T2W = make_pose(R, [0.1, 0.2, 0.3])
    n = R[:, 2]
    return np.r_[n, -n @ T2W[:3, 3]], T2W


def cell_doc(flat: Gripper, mesh_path: Path, plane: np.ndarray, T2W: np.ndarray,
             grasps: list[ExecGrasp]) -> dict:
    entries = []
    for k, g in enumerate(grasps):
        pose, pre = T2W @ g.gripper2table, T2W @ g.pregrasp2table
        a = pose[:3, 3] - pre[:3, 3]
        entries.append({"rank": k + 1, "pose": pose.tolist(), "pregrasp_pose": pre.tolist(),
                        "joints": {"finger_joint": float(g.joints[0])},
                        "open_joints": {"finger_joint": float(g.open_joints[0])},
                        "approach": (a / np.linalg.norm(a)).tolist()})
    return {"format": "isfgrasp.grasps/1", "object": {"path": str(mesh_path), "scale": 1.0},
            "gripper": {"name": flat.name, "path": str(flat.path), "builtin": None},
            "scene": {"table": plane.tolist()}, "grasps": entries}


def test_simulate_on_the_files_table_at_the_object_pose(flat: Gripper, cache: Path,
                                                       tmp_path: Path) -> None:
    from isfgrasp.sim import simulate_grasps

    mesh_path = tmp_path / "box.stl"
    box().export(mesh_path)
    plane, T2W = tilted_table()
    doc = cell_doc(flat, mesh_path, plane, T2W, [top_grasp(), top_grasp(palm_z=0.025)])
    grasps = tmp_path / "grasps.json"
    grasps.write_text(json.dumps(doc))
    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps((T2W @ resting(0.0)).tolist()))
    report = simulate_grasps(grasps, object_pose=pose, cache=str(cache))
    ok, low = report.grasps
    assert ok.success, ok.lift
    assert not low.success and "collision on approach" in low.lift.reason
    # the part floats 5 mm above the table: it drops before the hand comes
    pose.write_text(json.dumps((T2W @ resting(0.0) @ make_pose(translation=[0, 0, 0.005])
                                ).tolist()))
    moved = simulate_grasps(grasps, object_pose=pose, cache=str(cache), top=1).grasps[0]
    assert not moved.success and moved.lift.reason.startswith("moved before contact")
    # the object frame as the planned pose: the hand in the object frame
    assert np.allclose(ok.planned_pose, invert_pose(resting(0.0)) @ top_grasp().gripper2table)


def test_bad_object_pose_file_exits_2(flat: Gripper, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    from isfgrasp.cli import main

    mesh_path = tmp_path / "box.stl"
    box().export(mesh_path)
    plane, T2W = tilted_table()
    grasps = tmp_path / "grasps.json"
    grasps.write_text(json.dumps(cell_doc(flat, mesh_path, plane, T2W, [top_grasp()])))
    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps((2.0 * np.eye(4)).tolist()))
    out = tmp_path / "report.json"
    assert main(["simulate", str(grasps), "--object-pose", str(pose), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "pose.json" in err and "not rigid" in err and not out.exists()
    pose.write_text("[[1, 0, 0, 0], [0, 1, 0, 0]]")
    assert main(["simulate", str(grasps), "--object-pose", str(pose), "-o", str(out)]) == 2
    assert "4 rows of 4" in capsys.readouterr().err
    doc = json.loads(grasps.read_text())
    doc["scene"]["table"] = [0.0, 0.0, 0.5, 0.0]
    grasps.write_text(json.dumps(doc))
    pose.write_text(json.dumps(np.eye(4).tolist()))
    assert main(["simulate", str(grasps), "--object-pose", str(pose), "-o", str(out)]) == 2
    assert "scene.table" in capsys.readouterr().err


def test_simulate_table_reports_a_part_that_falls_over(flat: Gripper, cache: Path,
                                                      tmp_path: Path) -> None:
    from isfgrasp.sim import simulate_grasps

    mesh = box()  # file orientation on an edge: it falls over on the table
    mesh.apply_transform(trimesh.transformations.rotation_matrix(math.radians(30), [1, 0, 0]))
    path = tmp_path / "edge.stl"
    mesh.export(path)
    doc = {"format": "isfgrasp.grasps/1", "object": {"path": str(path), "scale": 1.0},
           "gripper": {"name": flat.name, "path": str(flat.path), "builtin": None},
           "grasps": [{"rank": 1, "pose": make_pose(DOWN, [0, 0, 0.05]).tolist(),
                       "joints": {"finger_joint": 0.0125}}]}
    report = simulate_grasps(doc, table=True, cache=str(cache), margin=False)
    (g,) = report.grasps
    assert not g.success and g.lift.reason.startswith("moved before contact")
    assert any("file orientation" in n for n in report.notes)


# ------------------------------------------------------------------ sequential picking

KINDS = {"ok", "no_grasp", "pregrasp_collision", "approach_collision", "moved_before_contact",
         "closed_on_nothing", "slipped", "lifted_several", "simulator"}


def pick_parts() -> list[trimesh.Trimesh]:
    """Near-cubes: every resting pose is 20-26 mm tall and 20-26 mm wide (a 10-30 mm jaw)."""
    return [trimesh.creation.box([0.022, 0.024, 0.026]),
            trimesh.creation.box([0.020, 0.025, 0.023]),
            trimesh.creation.cylinder(radius=0.011, height=0.024, sections=10)]


def test_a_small_pick_run(flat: Gripper, cache: Path, monkeypatch: pytest.MonkeyPatch
                          ) -> None:
    import isfgrasp.sim.pick as pick_module
    from isfgrasp.cell import CellConfig
    from isfgrasp.planner import PlanConfig
    from isfgrasp.sim.pick import PickAttempt, PickConfig, pick, pick_dict

    seeds: list[int] = []
    plan = pick_module._plan

    def recording(*args, **kwargs):  # type: ignore[no-untyped-def]
        seeds.append(args[3].plan.seed)  # the CellConfig of this attempt
        return plan(*args, **kwargs)

    monkeypatch.setattr(pick_module, "_plan", recording)
    parts = pick_parts()
    report = pick([(p, 1.0) for p in parts], flat, views=1, seed=0, cache=str(cache),
                  config=PickConfig(width=320, height=240),
                  cell_config=CellConfig(plan=PlanConfig(samples=30, seed=0),
                                         table=(0.0, 0.0, 1.0, 0.0)))
    attempts = report.attempts
    assert 1 <= len(attempts) <= 6 and report.n_parts == 3
    picked = [a.picked for a in attempts if a.picked is not None]
    assert report.cleared == len(picked) == len(set(picked)) >= 1
    on = {0, 1, 2}
    for a in attempts:
        assert set(a.on_table) == on and a.kind in KINDS and (a.kind == "ok") == (a.picked
                                                                               is not None)
        assert a.kind == "ok" or a.reason
        if a.picked is not None:
            # the part that came up is the one the plan grasped: of the parts on the table
            # (boxes at their poses before the attempt), the planned contact centre lies
            # nearest to it, within half a pad's height (8 mm)
            T = np.asarray(a.grasp["pose"])
            c = T[:3, :3] @ flat.contact_center(np.asarray(a.grasp["joints"])) + T[:3, 3]

            def gap(i: int, c: np.ndarray = c, a: PickAttempt = a) -> float:
                local = (invert_pose(a.part_poses[i]) @ np.r_[c, 1.0])[:3]
                lo, hi = parts[i].bounds
                return float(np.linalg.norm(local - np.clip(local, lo, hi)))

            gaps = {i: gap(i) for i in a.on_table}
            assert min(gaps, key=gaps.__getitem__) == a.picked and gaps[a.picked] < 0.008
            on.discard(a.picked)
    if report.cleared < 3:
        assert len(attempts) == 6  # it stops only when the table is clear or at 2 N
    doc = json.loads(json.dumps(pick_dict(report), allow_nan=False))
    assert doc["summary"]["cleared"] == report.cleared
    assert len(doc["attempts"]) == len(attempts)
    # every attempt plans anew, with its own planner seed: 0, 1, 2, ...
    assert seeds == list(range(len(attempts)))


def test_a_grasp_that_repeats_a_miss_is_passed_over(flat: Gripper) -> None:
    """The flat jaw from above at q = 10 mm: its pads' centres lie 10 mm either side of
    the palm's axis. The same jaw turned half round about its approach repeats it; shifted
    4 mm it repeats within 5 mm, shifted 6 mm (or one finger off) it does not. The next
    ranked grasp that repeats no miss is executed; when all repeat, the top one."""
    from types import SimpleNamespace

    from isfgrasp.frames import axis_angle_rotations
    from isfgrasp.sim.pick import _first_new, contact_points, repeats

    q = np.array([0.010])

    def grasp(x: float = 0.0, turn: float = 0.0):  # type: ignore[no-untyped-def]
        R = DOWN @ axis_angle_rotations(np.array([[0.0, 0.0, 1.0]]), np.array([math.sin(turn)]),
                                        np.array([math.cos(turn)]))[0]
        return SimpleNamespace(gripper2object=make_pose(R, [x, 0.0, 0.045]), joints=q)

    top = contact_points(flat, grasp())
    c = top.mean(axis=0)
    np.testing.assert_allclose(np.sort(np.linalg.norm(top - c, axis=1)), [0.010, 0.010],
                               atol=1e-6)
    assert repeats(contact_points(flat, grasp(turn=math.pi)), [top], 0.005)
    assert repeats(contact_points(flat, grasp(x=0.004)), [top], 0.005)
    assert not repeats(contact_points(flat, grasp(x=0.006)), [top], 0.005)
    assert not repeats(contact_points(flat, grasp(turn=math.pi / 2)), [top], 0.005)
    g0, g1, g2 = grasp(), grasp(turn=math.pi), grasp(x=0.02)
    assert _first_new(flat, [g0, g1, g2], [top], 0.005) == (g2, 2)
    assert _first_new(flat, [g0, g1], [top], 0.005) == (g0, 0)
    assert _first_new(flat, [g0, g2], [top], 0.0) == (g0, 0)
    assert _first_new(flat, [], [top], 0.005) == (None, 0)


def test_cli_pick(flat: Gripper, cache: Path, tmp_path: Path,
                  monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from isfgrasp.cli import main

    monkeypatch.setenv("ISFGRASP_CACHE", str(cache.parent))
    part, part_m = tmp_path / "cube.stl", tmp_path / "cube_m.stl"
    pick_parts()[0].apply_scale(1000.0).export(part)  # millimetres
    pick_parts()[1].export(part_m)  # metres
    out, png = tmp_path / "pick.json", tmp_path / "pick.png"
    assert main(["pick", str(part), str(part_m), "--gripper", str(flat.path), "--scale",
                 "0.001", "1", "--samples", "30", "--max-attempts", "1", "-o", str(out),
                 "--image", str(png)]) == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "isfgrasp.pickreport/1" and len(doc["attempts"]) == 1
    assert abs(doc["parts"][0]["mass_kg"] - 1000 * 0.022 * 0.024 * 0.026) < 1e-6
    assert abs(doc["parts"][1]["mass_kg"] - 1000 * 0.020 * 0.025 * 0.023) < 1e-6
    assert png.read_bytes().startswith(b"\x89PNG")
    assert "of 2 parts in 1 attempts" in capsys.readouterr().err
    # three scales for two parts: refused before any work
    assert main(["pick", str(part), str(part_m), "--gripper", "flat", "--scale", "1", "1",
                 "1", "-o", str(tmp_path / "three.json")]) == 2
    assert not (tmp_path / "three.json").exists()
    assert main(["pick", str(tmp_path / "none.stl"), "--gripper", "flat", "-o",
                 str(tmp_path / "none.json")]) == 2
    assert not (tmp_path / "none.json").exists()


def test_pick_refuses_a_part_in_the_wrong_units(flat: Gripper, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """A 24 mm cube read as millimetres is 24 um across: dropped on the table no camera
    would see it, and the run said 'cleared 0 of 1 parts in 0 attempts' with exit 0. It is
    refused before any work, naming the part's file and the units that make it fit."""
    from isfgrasp.cli import main
    from isfgrasp.sim.pick import load_parts

    part = tmp_path / "cube_m.stl"
    pick_parts()[0].export(part)  # metres
    lo, hi = flat.width_range()
    assert lo <= 0.022 <= hi  # in metres it fits the jaw (and loads)
    assert len(load_parts([(part, 1.0)], flat)[0]) == 1
    with pytest.raises(InputError, match=r"cube_m\.stl.*units are probably m"):
        load_parts([(part, 0.001)], flat)
    out = tmp_path / "pick.json"
    assert main(["pick", str(part), "--gripper", str(flat.path), "--units", "mm", "-o",
                 str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--units m" in err[0] and "cube_m.stl" in err[0]
    assert not out.exists()


def test_pick_part_scales() -> None:
    import argparse

    from isfgrasp.errors import InputError
    from isfgrasp.sim.cli import part_scales

    def ns(**kw: object) -> argparse.Namespace:
        return argparse.Namespace(**{"parts": ["a", "b"], "units": None, "scale": None, **kw})

    assert part_scales(ns()) == [1.0, 1.0]
    assert part_scales(ns(units="mm")) == [0.001, 0.001]
    assert part_scales(ns(units="cm")) == [0.01, 0.01]
    assert part_scales(ns(scale=[0.001, 1.0])) == [0.001, 1.0]
    with pytest.raises(InputError, match="3 scales for 2 parts"):
        part_scales(ns(scale=[1.0, 1.0, 1.0]))


def test_a_mesh_placed_off_the_grasps_contacts_is_warned_about(
        caplog: pytest.LogCaptureFixture) -> None:
    from isfgrasp.sim.posed import contact_gap
    from isfgrasp.sim.simulate import _placement_notes

    # contacts at the centres of the box's two 40 x 30 faces (x = -+10 mm); the box moved
    # 10 mm along x puts one inside it and one outside, each 10 mm from its surface
    entries = [{"fingers": [{"contact_centroid": [-0.01, 0.0, 0.0]},
                            {"contact_centroid": [0.01, 0.0, 0.0]}, {"contact_centroid": None}]}]
    assert contact_gap(box(), np.eye(4), entries) == pytest.approx(0.0, abs=1e-9)
    moved = make_pose(translation=[0.01, 0.0, 0.0])
    assert contact_gap(box(), moved, entries) == pytest.approx(0.01, abs=1e-9)
    assert contact_gap(box(), moved, [{"rank": 1}]) is None  # a version-1 file
    cloud_doc = {"scene": {"viewpoints": [[0.3, 0.0, 0.3]]}}
    assert _placement_notes(cloud_doc, entries, box(), np.eye(4)) == []
    notes = _placement_notes(cloud_doc, entries, box(), moved)
    assert len(notes) == 1 and "median 10.0 mm" in notes[0] and "--object-pose" in notes[0]
    notes = _placement_notes(cloud_doc, entries, box(), None)  # identity assumed: said
    assert len(notes) == 1 and "no --object-pose" in notes[0]
    assert _placement_notes({"scene": {"viewpoints": []}}, entries, box(), None) == []
    assert "no --object-pose" in caplog.text


def test_simulating_a_cloud_plan_without_the_mesh_names_the_fix(
        flat: Gripper, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from isfgrasp.cli import main

    cloud = tmp_path / "view.pcd"
    cloud.write_text("not read")
    doc = cell_doc(flat, cloud, np.array([0.0, 0.0, 1.0, 0.0]), np.eye(4), [top_grasp()])
    doc["object"]["views"] = [str(cloud)]
    doc["scene"]["viewpoints"] = [[0.3, 0.0, 0.3]]
    grasps = tmp_path / "grasps.json"
    grasps.write_text(json.dumps(doc))
    out = tmp_path / "report.json"
    assert main(["simulate", str(grasps), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "planned on camera clouds" in err[0], err
    assert "--object MESH" in err[0] and "--object-pose" in err[0] and not out.exists()


@pytest.mark.parametrize(("kw", "field"), [({"max_attempts": 0}, "--max-attempts"),
                                           ({"retry_distance": -1.0}, "--retry-distance"),
                                           ({"distance": 0.0}, "PickConfig.distance")])
def test_a_bad_pick_setting_names_its_option_and_the_fix(kw: dict, field: str) -> None:
    from isfgrasp.sim.pick import PickConfig

    with pytest.raises(InputError) as err:
        PickConfig(**kw).validate()
    assert err.value.field == field and err.value.fix
