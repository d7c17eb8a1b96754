"""The HTML viewer (``isfgrasp view``): data checked against closed forms, and the page
loaded in a real headless Chromium whose screenshots are read back pixel by pixel.

The scene is a cylinder r = 10 mm along the object z axis held by the built-in
``groove-r10`` with its groove axis on the cylinder's axis; grasp 1 comes from +x at
z = +15 mm, grasp 2 from -x at z = -15 mm. The test projects known points of the part
and the hand with its own pinhole camera (the camera documented in ``docs/viewer.md``)
and checks the colour the browser drew there.
"""

from __future__ import annotations

import base64
import json
import math
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh

from isfgrasp.builtin import builtin_gripper_path
from isfgrasp.cli import main
from isfgrasp.errors import GraspFileError, InputError, ObjectFormatError
from isfgrasp.gripper import load_gripper
from isfgrasp.viewer import viewer_data, write_viewer

RADIUS, HEIGHT = 0.010, 0.060
GROOVE_AXIS_Q = 0.008623  # finger_joint putting both groove axes on the centre line
Q_TOUCH = 0.009  # groove 0.38 mm off the cylinder: within the 1.5 mm coverage distance
Q_OPEN = 0.015  # 6.4 mm off: nowhere within it
SIZE = (640, 480)

CHROMIUM = next((p for p in map(shutil.which, ("chromium", "chromium-browser",
                                                "google-chrome")) if p), None)
needs_browser = pytest.mark.skipif(CHROMIUM is None and not os.environ.get("CI"),
                                   reason="no chromium on this machine (CI installs it)")


# ------------------------------------------------------------------------ the scene


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def grasp_pose(side: int) -> np.ndarray:
    """side +1: palm at +x approaching -x, groove axis on the object z axis at z = +15 mm
    (base x -> object y, base y -> -z, base z -> -x); side -1: the same turned 180 degrees
    about z and moved to z = -15 mm."""
    R = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
    t = np.array([0.03, 0.0, 0.015])  # groove axis (base x = 0, z = 0.03) -> (0, 0, 0.015)
    if side < 0:
        R, t = _rot_z(math.pi) @ R, np.array([-0.03, 0.0, -0.015])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def entry(rank: int, T: np.ndarray, q: float, **extra: Any) -> dict[str, Any]:
    return {"rank": rank, "pose": T.tolist(), "joints": {"finger_joint": q}, "width": 2 * q,
            "fit_error_mm": 0.1 * rank, "coverage": {"finger_left": 0.5, "finger_right": 0.4},
            "collision_free": True, "executable": True, "hold_force_n": 0.25 * rank, **extra}


@pytest.fixture(scope="module")
def gripper_toml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return builtin_gripper_path("groove-r10", cache_dir=tmp_path_factory.mktemp("grippers"))


@pytest.fixture(scope="module")
def cylinder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("part") / "cylinder.stl"
    trimesh.creation.cylinder(radius=RADIUS, height=HEIGHT, sections=96).export(path)
    return path


def grasps_file(path: Path, object_path: Path, gripper_toml: Path,
                grasps: list[dict[str, Any]], **top: Any) -> Path:
    doc = {"format": "isfgrasp.grasps/1",
           "object": {"path": str(object_path), "scale": 1.0},
           "gripper": {"name": "groove-r10", "path": str(gripper_toml), "builtin": None},
           "config": {"coverage_distance_m": 0.0015},
           "summary": {"samples": 2, "collision_free": 2, "executable": 2},
           "grasps": grasps, **top}
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture(scope="module")
def two_grasps(tmp_path_factory: pytest.TempPathFactory, cylinder: Path,
               gripper_toml: Path) -> Path:
    folder = tmp_path_factory.mktemp("two")
    doc = grasps_file(folder / "grasps.json", cylinder, gripper_toml,
                      [entry(1, grasp_pose(+1), Q_TOUCH), entry(2, grasp_pose(-1), Q_OPEN)])
    return write_viewer(doc, folder / "grasps.html")


# ------------------------------------------------------------------------ browser


def screenshot(html: Path, fragment: str, out: Path) -> np.ndarray:
    """``html#fragment`` rendered by headless Chromium at :data:`SIZE`; RGB in [0, 1].
    The page's DOM after its script ran is left in ``out.with_suffix(".html")``.

    The browser may not resolve any host name, so the page works without a network."""
    import matplotlib.image

    assert CHROMIUM is not None, "chromium is not installed (.ci/run installs it)"
    profile = out.with_suffix(".profile")
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", "--host-resolver-rules=MAP * ~NOTFOUND",
           "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars",
           f"--user-data-dir={profile}", f"--window-size={SIZE[0]},{SIZE[1]}",
           "--virtual-time-budget=4000", f"--screenshot={out}", "--dump-dom",
           html.resolve().as_uri() + (f"#{fragment}" if fragment else "")]
    try:
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=120,
                             stdin=subprocess.DEVNULL)
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    assert out.is_file(), f"no screenshot ({run.returncode}): {run.stderr[-2000:]}"
    out.with_suffix(".html").write_text(run.stdout)
    assert 'data-viewer-ready="1"' in run.stdout and 'data-viewer-error="' not in run.stdout, \
        run.stdout[-3000:]
    img = matplotlib.image.imread(out)
    assert img.shape[:2] == (SIZE[1], SIZE[0])
    return np.asarray(img[..., :3], dtype=np.float64)


def camera(data: dict[str, Any], az_deg: float, el_deg: float):
    """The page's camera (docs/viewer.md), by the test's own pinhole model: returns a
    function object point (m) -> pixel (column, row)."""
    v = data["view"]
    W, H = SIZE
    target, up = np.array(v["target"]), np.array(v["up"])
    e1, e2 = np.array(v["e1"]), np.array(v["e2"])
    fovy = math.radians(v["fov_deg"])
    fovx = 2 * math.atan(math.tan(fovy / 2) * W / H)
    dist = v["radius"] / math.sin(min(fovx, fovy) / 2)
    a, e = math.radians(az_deg), math.radians(el_deg)
    eye = target + dist * (math.cos(e) * math.cos(a) * e1 + math.cos(e) * math.sin(a) * e2
                           + math.sin(e) * up)
    f = (target - eye) / np.linalg.norm(target - eye)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    focal = (H / 2) / math.tan(fovy / 2)

    def project(p_m: Any) -> tuple[int, int]:
        d = np.asarray(p_m, dtype=np.float64) * 1e3 - eye
        z = d @ f
        return round(W / 2 + focal * (d @ s) / z), round(H / 2 - focal * (d @ u) / z)

    return project


def colour_at(img: np.ndarray, px: tuple[int, int], half: int = 2) -> np.ndarray:
    c, r = px
    return np.median(img[r - half:r + half + 1, c - half:c + half + 1].reshape(-1, 3), axis=0)


# colour classes of what the page draws (shaded): independent of the exact lighting
def is_background(c: np.ndarray) -> bool:
    return bool(np.all(np.abs(c - [0.969, 0.969, 0.973]) < 0.02))


def is_part(c: np.ndarray) -> bool:  # blue (0.42, 0.58, 0.80) shaded
    return bool(c[2] > c[0] + 0.15 and c[2] > c[1] + 0.05)


def is_palm(c: np.ndarray) -> bool:  # dark grey
    return bool(np.ptp(c) < 0.06 and 0.08 < c.mean() < 0.45)


def is_finger(c: np.ndarray) -> bool:  # light grey
    return bool(np.ptp(c) < 0.08 and 0.45 < c.mean() < 0.9)


def is_red(c: np.ndarray) -> bool:  # contact patch (through the see-through part)
    return bool(c[0] > c[1] + 0.15 and c[0] > c[2] + 0.08)


def is_ghost(c: np.ndarray) -> bool:  # green pre-grasp over the background
    return bool(c[1] > c[0] + 0.1 and c[1] > c[2] + 0.05)


def is_table(c: np.ndarray) -> bool:  # beige, translucent
    return bool(c[0] > c[2] + 0.08 and c[1] > c[2] + 0.04 and c[0] - c[1] < 0.15)


def mask(img: np.ndarray, test: Any) -> np.ndarray:
    return np.array([[test(c) for c in row] for row in img[::4, ::4]])


# ------------------------------------------------------------------------ data


def test_data_touch_flags_follow_the_gap(two_grasps: Path, cylinder: Path,
                                         gripper_toml: Path) -> None:
    data = viewer_data(two_grasps.with_suffix(".json"))
    g = load_gripper(gripper_toml)
    assert [p["name"] for p in data["patches"]] == [f.link for f in g.fingers]
    first, second = data["grasps"]
    for grasp, expected in ((first, 1), (second, 0)):  # 0.38 mm gap vs 6.4 mm gap
        for flags in grasp["touch"]:
            assert set(np.frombuffer(base64.b64decode(flags), np.uint8)) == {expected}
    # the poses are the link poses in the object frame, millimetres, column-major
    names = [link["name"] for link in data["links"]]
    poses = np.frombuffer(base64.b64decode(first["poses"]), "<f4").reshape(-1, 4, 4)
    left = poses[names.index("finger_left")].T
    expected = grasp_pose(+1) @ g.link_pose("finger_left", [Q_TOUCH])
    expected[:3, 3] *= 1e3
    np.testing.assert_allclose(left, expected, atol=1e-4)
    assert first["width_mm"] == pytest.approx(2e3 * Q_TOUCH)
    # framing: the part's box centre; the radius reaches the farthest gripper corner
    assert data["view"]["target"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)
    palm_corner = np.array([0.05, 0.03, 0.03])  # palm box of grasp 1, far corner
    assert data["view"]["radius"] >= 1e3 * np.linalg.norm(palm_corner) - 1e-3
    assert data["object"]["kind"] == "mesh" and data["scene"]["table"] is None


def test_large_cloud_is_thinned_to_max_points(tmp_path: Path, gripper_toml: Path) -> None:
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(1)
    pts = rng.normal(size=(30000, 3))
    pts = RADIUS * pts / np.linalg.norm(pts, axis=1, keepdims=True)  # a sphere r = 10 mm
    cloud = tmp_path / "sphere.npy"
    np.save(cloud, pts)
    doc = grasps_file(tmp_path / "s.json", cloud, gripper_toml,
                      [entry(1, grasp_pose(+1), Q_TOUCH)])
    data = viewer_data(doc, max_points=4000)
    shown = np.frombuffer(base64.b64decode(data["object"]["positions"]), "<f4").reshape(-1, 3)
    assert data["object"]["kind"] == "cloud" and data["object"]["total"] == 30000
    assert data["object"]["count"] == len(shown) and 1000 < len(shown) <= 4000
    # points of the cloud itself (millimetres, float32), spread over the whole sphere
    gap, _ = cKDTree(1e3 * pts).query(shown)
    assert gap.max() < 1e-3
    np.testing.assert_allclose(np.ptp(shown, axis=0), 2e3 * RADIUS, rtol=0.05)


def test_page_is_self_contained(two_grasps: Path) -> None:
    html = two_grasps.read_text(encoding="utf-8")
    assert "http://" not in html and "https://" not in html
    assert "<script src" not in html and "<link" not in html
    assert html.count("<script") == 2  # the embedded data and the renderer


# ------------------------------------------------------------------------ browser


@needs_browser
def test_browser_draws_part_and_gripper_and_steps(two_grasps: Path, tmp_path: Path) -> None:
    data = viewer_data(two_grasps.with_suffix(".json"))
    project = camera(data, -90.0, 0.0)  # from -y, object z up: screen right is +x
    one = screenshot(two_grasps, "grasp=1&az=-90&el=0&panel=0", tmp_path / "one.png")
    two = screenshot(two_grasps, "grasp=2&az=-90&el=0&panel=0", tmp_path / "two.png")
    palm1, palm2 = (0.04, 0.0, 0.015), (-0.04, 0.0, -0.015)  # palm centres
    near_finger1 = (0.01, -(Q_TOUCH + 0.004), 0.015)  # outer part of the finger at -y
    part_front = (0.0, -RADIUS, -0.015)  # below grasp 1's fingers
    part_back = (0.0, -RADIUS, 0.015)  # above grasp 2's fingers
    assert is_palm(colour_at(one, project(palm1))), colour_at(one, project(palm1))
    assert is_finger(colour_at(one, project(near_finger1))), colour_at(one, project(near_finger1))
    assert is_part(colour_at(one, project(part_front))), colour_at(one, project(part_front))
    assert is_background(colour_at(one, project(palm2)))
    # grasp 2: the hand moved to the other side, the part stays
    assert is_palm(colour_at(two, project(palm2))), colour_at(two, project(palm2))
    assert is_background(colour_at(two, project(palm1)))
    assert is_part(colour_at(two, project(part_back)))
    # the part's silhouette: 20 x 60 mm about the image centre (perspective: +-15 %)
    blue = np.argwhere(mask(one, is_part)) * 4
    rows, cols = np.ptp(blue[:, 0]), np.ptp(blue[:, 1])
    top, bottom = project((0.0, -RADIUS, HEIGHT / 2))[1], project((0.0, -RADIUS, -HEIGHT / 2))[1]
    assert rows == pytest.approx(bottom - top, rel=0.15)
    assert rows / cols == pytest.approx(HEIGHT / (2 * RADIUS), rel=0.2)
    changed = np.any(np.abs(one - two) > 0.1, axis=2).mean()
    assert changed > 0.02


@needs_browser
def test_browser_contact_patch_seen_through_the_part(two_grasps: Path, tmp_path: Path) -> None:
    data = viewer_data(two_grasps.with_suffix(".json"))
    project = camera(data, -90.0, 60.0)
    patch = project((0.0, Q_TOUCH, 0.015))  # far finger's patch centroid, facing the camera
    shaded = screenshot(two_grasps, "grasp=1&az=-90&el=60&panel=0", tmp_path / "opaque.png")
    clear = screenshot(two_grasps, "grasp=1&az=-90&el=60&seethrough=1&panel=0",
                       tmp_path / "clear.png")
    assert is_part(colour_at(shaded, patch))  # hidden behind the part
    assert is_red(colour_at(clear, patch)), colour_at(clear, patch)


@needs_browser
def test_browser_robot_cell_table_pregrasp_and_cloud(tmp_path: Path, cylinder: Path,
                                                      gripper_toml: Path) -> None:
    pre = grasp_pose(+1)
    pre[:3, 3] += [0.05, 0.0, 0.0]  # backed off 5 cm along -approach
    # a point cloud of the cylinder's side, in millimetres
    rng = np.random.default_rng(0)
    a, z = rng.uniform(0, 2 * math.pi, 20000), rng.uniform(-HEIGHT / 2, HEIGHT / 2, 20000)
    cloud = tmp_path / "cloud.xyz"
    np.savetxt(cloud, 1e3 * np.column_stack([RADIUS * np.cos(a), RADIUS * np.sin(a), z]))
    doc = grasps_file(tmp_path / "cell.json", cloud, gripper_toml,
                      [entry(1, grasp_pose(+1), Q_TOUCH, pregrasp_pose=pre.tolist(),
                             open_joints={"finger_joint": Q_OPEN})],
                      scene={"table": [0.0, 0.0, -2.0, -0.06],  # z = -0.03, scaled, flipped
                             "viewpoints": [[0.0, -0.3, 0.3]]})
    data = json.loads(doc.read_text())  # as the cell writes it: the clouds as views
    data["object"] = {"path": None, "views": [cloud.name], "scale": 0.001}
    doc.write_text(json.dumps(data))
    html = tmp_path / "cell.html"
    assert main(["view", str(doc), "-o", str(html)]) == 0
    vd = viewer_data(doc)
    assert vd["object"]["kind"] == "cloud" and vd["object"]["count"] == 20000
    # the plane normalised and turned to the cameras' side: z = -30 mm, up +z
    assert vd["scene"]["table"]["plane"] == pytest.approx([0.0, 0.0, 1.0, 30.0])
    assert vd["view"]["up"] == pytest.approx([0.0, 0.0, 1.0])
    # cloud points within 3 mm of the table are flagged (drawn as table) and not framed
    shown = np.frombuffer(base64.b64decode(vd["object"]["positions"]), "<f4").reshape(-1, 3)
    flags = np.frombuffer(base64.b64decode(vd["object"]["on_table"]), np.uint8)
    np.testing.assert_array_equal(flags.astype(bool), shown[:, 2] <= -27.0)
    assert vd["view"]["target"][2] == pytest.approx(0.5 * (shown[~flags.astype(bool), 2].min()
                                                           + 30.0), abs=1e-3)
    # the pre-grasp hand at the open joints: left finger at +15 mm along the closing axis
    names = [link["name"] for link in vd["links"]]
    ghost = np.frombuffer(base64.b64decode(vd["grasps"][0]["pregrasp"]), "<f4").reshape(-1, 4, 4)
    np.testing.assert_allclose(ghost[names.index("finger_left")].T[:3, 3],
                               [80.0, 1e3 * Q_OPEN, 15.0], atol=1e-3)
    img = screenshot(html, "grasp=1&az=-90&el=30&panel=0", tmp_path / "cell.png")
    project = camera(vd, -90.0, 30.0)
    ghost_palm = project((0.09, 0.0, 0.015))
    assert is_ghost(colour_at(img, ghost_palm)), colour_at(img, ghost_palm)
    table = project((-0.05, -0.02, -0.03))
    assert is_table(colour_at(img, table)), colour_at(img, table)
    assert is_palm(colour_at(img, project((0.04, 0.0, 0.015))))
    c, r = project((0.0, -RADIUS, -0.015))  # the cloud's front, below the fingers
    window = img[r - 6:r + 7, c - 6:c + 7].reshape(-1, 3)
    assert np.mean([is_part(p) for p in window]) > 0.3


@needs_browser
def test_browser_on_a_planned_file(tmp_path: Path, cylinder: Path, gripper_toml: Path) -> None:
    from isfgrasp.io import grasps_document, write_grasps
    from isfgrasp.objects import load_object
    from isfgrasp.planner import PlanConfig, Planner

    g = load_gripper(gripper_toml)
    result = Planner(g, PlanConfig(samples=12, seed=0)).plan(load_object(cylinder))
    doc = grasps_document(result, g, object_path=str(cylinder), scale=1.0,
                          include_colliding=True)
    assert len(doc["grasps"]) >= 2
    path = write_grasps(tmp_path / "planned.json", doc)
    html = tmp_path / "planned.html"
    assert main(["view", str(path), "-o", str(html)]) == 0
    one = screenshot(html, "", tmp_path / "p1.png")
    two = screenshot(html, "grasp=2", tmp_path / "p2.png")
    for img in (one, two):
        assert mask(img, is_part).sum() > 100
        assert (mask(img, is_palm) | mask(img, is_finger)).sum() > 100
    assert np.any(np.abs(one - two) > 0.1, axis=2).mean() > 0.005
    # the panel shows the second grasp's figures as the file has them
    dom = (tmp_path / "p2.html").read_text()
    second = doc["grasps"][1]
    assert 'data-grasp="2"' in dom
    assert f"<td>rank</td><td>{second['rank']}</td>" in dom
    assert f"<td>fit error</td><td>{second['fit_error_mm']:.3f} mm</td>" in dom
    hold = second["hold_force_n"]
    assert ("no grip force holds it" if hold is None else f"{hold:.3f} N per finger") in dom
    for link, value in second["coverage"].items():
        assert f"{link} {round(100 * value)} %" in dom


# ------------------------------------------------------------------------ bad input


def test_bad_input_is_a_package_error_and_writes_nothing(tmp_path: Path, cylinder: Path,
                                                         gripper_toml: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    out = tmp_path / "v.html"
    good = [entry(1, grasp_pose(+1), Q_TOUCH)]
    cases: list[tuple[Path, type[Exception]]] = [(tmp_path / "missing.json", GraspFileError)]
    notjson = tmp_path / "notjson.json"
    notjson.write_text("{ not json")
    cases.append((notjson, GraspFileError))
    cases.append((grasps_file(tmp_path / "noobj.json", tmp_path / "gone.stl", gripper_toml,
                              good), ObjectFormatError))
    bad_pose = entry(1, grasp_pose(+1), Q_TOUCH)
    bad_pose["pose"][0][0] = 2.0  # not a rotation
    cases.append((grasps_file(tmp_path / "pose.json", cylinder, gripper_toml, [bad_pose]),
                  GraspFileError))
    cases.append((grasps_file(tmp_path / "joint.json", cylinder, gripper_toml,
                              [entry(1, grasp_pose(+1), float("nan"))]), GraspFileError))
    cases.append((grasps_file(tmp_path / "pre.json", cylinder, gripper_toml,
                              [entry(1, grasp_pose(+1), Q_TOUCH, pregrasp_pose=[[1, 2]])]),
                  GraspFileError))
    cases.append((grasps_file(tmp_path / "table.json", cylinder, gripper_toml, good,
                              scene={"table": [0, 0, 0, 1]}), GraspFileError))
    cases.append((grasps_file(tmp_path / "views.json", cylinder, gripper_toml, good,
                              scene={"viewpoints": [[0, 1]]}), GraspFileError))
    for path, error in cases:
        with pytest.raises(error) as info:
            write_viewer(path, out)
        assert str(path.name) in str(info.value) or "gone.stl" in str(info.value)
        assert main(["view", str(path), "-o", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("isfgrasp: error:") and "\n" not in err
        assert not out.exists()
    # an existing page is left as it was; a directory as output is refused
    out.write_text("old page")
    assert main(["view", str(notjson), "-o", str(out)]) == 2
    assert out.read_text() == "old page"
    with pytest.raises(InputError, match="directory"):
        write_viewer(grasps_file(tmp_path / "ok.json", cylinder, gripper_toml, good), tmp_path)
    with pytest.raises(InputError, match="top"):
        write_viewer(tmp_path / "ok.json", out, top=0)
    assert sorted(p.name for p in tmp_path.glob("*.html")) == ["v.html"]


def test_a_camera_frame_cloud_and_a_mesh_on_a_table_are_shown_where_planned(
        tmp_path: Path) -> None:
    # the same view written in the world frame and in its camera's frame (planned with
    # --camera-pose) must be drawn at the same place, the world's; a mesh planned on a
    # table is drawn from its mesh (before: the camera-frame cloud was drawn in the camera
    # frame, 0.4 m from the grasps, and the mesh was read as a cloud and refused)
    from isfgrasp.camera import orbit_camera, render_depth, write_view

    part = trimesh.creation.box([0.02, 0.016, 0.024])
    part.apply_translation([0.0, 0.0, 0.012])
    table = trimesh.creation.box([0.3, 0.3, 0.02])
    table.apply_translation([0.0, 0.0, -0.01])
    cam = orbit_camera([0, 0, 0.01], 0.4, 45, 30.0, width=320, height=240)
    image = render_depth([part, table], cam)
    world = write_view(tmp_path / "world.pcd", image)
    camera = write_view(tmp_path / "camera.pcd", image, frame="camera")
    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps(cam.camera2world.tolist()))
    mesh = tmp_path / "part.stl"
    part.export(mesh)
    shown = []
    for name, argv in (("w", [str(world), "--table", "auto"]),
                       ("c", [str(camera), "--camera-pose", str(pose)]),
                       ("m", [str(mesh), "--table", "0", "0", "1", "0"])):
        out = tmp_path / f"{name}.json"
        assert main(["plan", *argv, "--gripper", "groove-r10", "--samples", "4",
                     "-o", str(out)]) == 0
        data = viewer_data(out)
        shown.append(np.frombuffer(base64.b64decode(data["object"]["positions"]),
                                   "<f4").reshape(-1, 3))
    np.testing.assert_allclose(shown[1], shown[0], atol=1e-2)  # mm, float32 files
    assert data["object"]["kind"] == "mesh"
