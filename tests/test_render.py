"""Tests of isfgrasp.render: PNGs written whole, of the documented size, not blank; the
empty result; atomic writes; the ISF error plot; the camera of the grasp panels."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from isfgrasp import render
from isfgrasp.builtin import builtin_gripper_path
from isfgrasp.errors import InputError
from isfgrasp.fitting import FitResult
from isfgrasp.gripper import Gripper, load_gripper
from isfgrasp.objects import object_from_mesh, object_from_points
from isfgrasp.planner import Grasp, PlanConfig, Planner, PlanResult, Scene

PIL = pytest.importorskip("PIL.Image")

# ------------------------------------------------------------------------- builders


@pytest.fixture(scope="module")
def gripper(tmp_path_factory: pytest.TempPathFactory) -> Gripper:
    """The built-in groove-r10 jaw (R10 groove along y, approach +z, width 2 q)."""
    return load_gripper(builtin_gripper_path("groove-r10",
                                             cache_dir=tmp_path_factory.mktemp("grippers")))


def bar_mesh() -> trimesh.Trimesh:
    """A 40 mm cylinder of radius 9 mm along y, centred at the origin."""
    m = trimesh.creation.cylinder(radius=0.009, height=0.04, sections=48)
    m.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    return m


def hand_grasp(gripper: Gripper, scene: Scene, *, turn: float = 0.0, q: float = 0.0078,
               collision_free: bool = True, sample: int = 0) -> Grasp:
    """The jaw closed on the bar: contact centre on the bar's axis, groove along it,
    turned by ``turn`` radians about the bar's axis."""
    joints = np.array([q])
    c = gripper.contact_center(joints)
    R = trimesh.transformations.rotation_matrix(turn, [0, 1, 0])[:3, :3]
    G = np.eye(4)
    G[:3, :3] = R
    G[:3, 3] = -R @ c
    cov = np.full(len(gripper.fingers), 1.0 if q < 0.009 else 0.0)
    hist = np.array([[3, 4e-3, 50, 3], [3, 2e-3, 60, 2], [2, 1e-3, 90, 2], [1, 5e-4, 150, 2],
                     [0, 3e-4, 280, 1], [0, 2.9e-4, 281, 1]])
    fit = FitResult(G, joints, 2.9e-4, True, len(hist), hist)
    return Grasp(G, joints, gripper.width(joints), 2.9e-4, 0.9, cov, collision_free,
                 0.0, 0, sample, fit)


def make_result(gripper: Gripper, scene: Scene, grasps: list[Grasp],
                samples: list[Grasp] | None = None) -> PlanResult:
    return PlanResult(grasps, samples if samples is not None else list(grasps),
                      {"preprocess_s": 0.0, "plan_s": 0.0}, PlanConfig(), scene)


@pytest.fixture(scope="module")
def bar_scene(gripper: Gripper) -> Scene:
    return Planner(gripper, PlanConfig(clusters=4)).prepare(object_from_mesh(bar_mesh()))


@pytest.fixture(scope="module")
def bar_result(gripper: Gripper, bar_scene: Scene) -> PlanResult:
    good = [hand_grasp(gripper, bar_scene, turn=t, sample=i)
            for i, t in enumerate((0.0, 1.2))]
    bad = hand_grasp(gripper, bar_scene, turn=2.0, q=0.005, collision_free=False, sample=2)
    return make_result(gripper, bar_scene, good, [*good, bad])


def read_png(path: Path) -> np.ndarray:
    with PIL.open(path) as im:
        assert im.format == "PNG"
        return np.asarray(im.convert("RGB"), dtype=np.float64)


def expected_pixels(n_grasps: int, dpi: int) -> tuple[int, int]:
    w, h = render.figure_size(n_grasps)
    return round(h * dpi), round(w * dpi)


def red_fraction(img: np.ndarray) -> float:
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return float(np.mean((r > 150) & (g < 60) & (b < 60)))


# --------------------------------------------------------------------------- grasps


def test_grasp_png_has_expected_size_and_content(tmp_path: Path, gripper: Gripper,
                                                 bar_result: PlanResult) -> None:
    out = render.render_grasps(tmp_path / "grasps.png", bar_result, gripper, dpi=60)
    assert out == tmp_path / "grasps.png"
    img = read_png(out)
    assert img.shape[:2] == expected_pixels(2, 60)
    assert img.std() > 20.0  # not blank
    assert red_fraction(img) > 1e-4  # contact patches drawn
    assert list(tmp_path.iterdir()) == [out]  # no temporary file left


def test_top_limits_panels(tmp_path: Path, gripper: Gripper, bar_result: PlanResult) -> None:
    out = render.render_grasps(tmp_path / "one.png", bar_result, gripper, top=1, dpi=40,
                               title="custom")
    assert read_png(out).shape[:2] == expected_pixels(1, 40)


def test_layout() -> None:
    assert [render.figure_layout(n) for n in range(6)] == [
        (1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (2, 3)]
    w, h = render.figure_size(3)
    assert (w, h) == pytest.approx((2 * render.PANEL_INCHES[0], 2 * render.PANEL_INCHES[1]
                                    + render.figure_size(0)[1] - render.PANEL_INCHES[1]))


def test_empty_result_still_draws_the_object(tmp_path: Path, gripper: Gripper,
                                             bar_scene: Scene,
                                             bar_result: PlanResult) -> None:
    colliding = [dataclasses.replace(g, collision_free=False) for g in bar_result.samples]
    empty = make_result(gripper, bar_scene, [], colliding)
    assert render.empty_message(empty).startswith("no collision-free grasp found")
    out = render.render_grasps(tmp_path / "none.png", empty, gripper, dpi=60)
    img = read_png(out)
    assert img.shape[:2] == expected_pixels(0, 60)
    blue = (img[..., 2] > img[..., 0] + 40) & (img[..., 2] > 120)
    assert blue.mean() > 0.02  # the object
    assert red_fraction(img) > 1e-4  # the message


def test_empty_message_says_why_when_some_samples_were_free(gripper: Gripper,
                                                            bar_scene: Scene,
                                                            bar_result: PlanResult) -> None:
    msg = render.empty_message(make_result(gripper, bar_scene, [], bar_result.samples))
    assert "2 of 3 samples are collision-free" in msg.replace("\n", " ")


def test_point_cloud_object(tmp_path: Path, gripper: Gripper) -> None:
    pts, _ = trimesh.sample.sample_surface(bar_mesh(), 4000, seed=0)
    scene = Planner(gripper, PlanConfig(clusters=3)).prepare(object_from_points(pts))
    assert scene.data.mesh is None
    result = make_result(gripper, scene, [hand_grasp(gripper, scene)])
    img = read_png(render.render_grasps(tmp_path / "cloud.png", result, gripper, dpi=50))
    assert img.shape[:2] == expected_pixels(1, 50)
    assert img.std() > 20.0


def test_real_plan_renders(tmp_path: Path, gripper: Gripper, bar_scene: Scene) -> None:
    result = Planner(gripper, PlanConfig(samples=6, clusters=4)).plan(bar_scene)
    out = render.render_grasps(tmp_path / "plan.png", result, gripper, dpi=40)
    n = min(3, len(result.grasps))
    assert read_png(out).shape[:2] == expected_pixels(n, 40)


def test_grasp_panel_camera_puts_palm_up(gripper: Gripper, bar_scene: Scene) -> None:
    """In the grasp panel the palm is drawn above the fingertips and the view is across
    the jaw (the closing axis lies in the picture plane)."""
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import proj3d

    grasp = hand_grasp(gripper, bar_scene, turn=0.7)
    fig = Figure(figsize=(4, 4))
    ax = fig.add_subplot(projection="3d")
    render.render_scene(ax, bar_scene, gripper, grasp, rank=1)
    M = ax.get_proj()

    def screen(p: np.ndarray) -> np.ndarray:
        return np.array(proj3d.proj_transform(*p, M)[:2])

    palm = np.zeros(3)
    tip = 1e3 * gripper.contact_center(grasp.joints)  # gripper frame, mm
    d = screen(tip) - screen(palm)
    assert d[1] < 0 and abs(d[1]) > 3 * abs(d[0])  # fingertips straight below the palm
    c = 1e3 * gripper.closing_axis(grasp.joints)
    s = screen(c) - screen(palm)
    assert abs(s[0]) > 3 * abs(s[1])  # closing axis horizontal


def test_section_touches_where_the_fit_is_tight(gripper: Gripper, bar_scene: Scene) -> None:
    """The section's patch profile is drawn dark red (touching) on a tight grasp and
    light red on a wide-open one."""
    from matplotlib.colors import to_rgb
    from matplotlib.figure import Figure

    def touching_share(q: float) -> float:
        ax = Figure().add_subplot()
        render.render_section(ax, bar_scene, gripper, hand_grasp(gripper, bar_scene, q=q))
        colours = np.concatenate([np.asarray(c.get_edgecolor())[:, :3]
                                  for c in ax.collections
                                  if np.asarray(c.get_linewidth()).max() > 2.0])
        return float(np.mean(np.all(np.isclose(colours, to_rgb(render.TOUCH_RGB)), axis=1)))

    assert touching_share(0.0078) > 0.5
    assert touching_share(0.015) == 0.0


# --------------------------------------------------------------------- atomic writes


def test_failed_write_leaves_no_file(tmp_path: Path, gripper: Gripper,
                                     bar_result: PlanResult,
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib.figure import Figure

    def broken(self: Figure, fh: object, **kwargs: object) -> None:
        fh.write(b"\x89PNG half")  # type: ignore[attr-defined]
        raise OSError("disk full")

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(OSError, match="disk full"):
        render.render_grasps(tmp_path / "g.png", bar_result, gripper, dpi=30)
    with pytest.raises(OSError, match="disk full"):
        render.plot_error_history(tmp_path / "h.png", [bar_result.grasps[0].fit.history])
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_the_old_file(tmp_path: Path, gripper: Gripper,
                                         bar_result: PlanResult,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib.figure import Figure

    old = tmp_path / "g.png"
    old.write_bytes(b"previous picture")

    def broken(self: Figure, fh: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(KeyboardInterrupt):
        render.render_grasps(old, bar_result, gripper, dpi=30)
    assert old.read_bytes() == b"previous picture"
    assert list(tmp_path.iterdir()) == [old]


def test_bad_arguments(tmp_path: Path, gripper: Gripper, bar_result: PlanResult) -> None:
    with pytest.raises(InputError, match="folder"):
        render.render_grasps(tmp_path / "missing" / "g.png", bar_result, gripper)
    with pytest.raises(InputError, match="top must be"):
        render.render_grasps(tmp_path / "g.png", bar_result, gripper, top=-1)
    with pytest.raises(InputError, match="dpi must be"):
        render.render_grasps(tmp_path / "g.png", bar_result, gripper, dpi=0)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- Fig. 4 plot


@pytest.mark.parametrize("yscale", ["log", "linear"])
def test_error_history_plot(tmp_path: Path, bar_result: PlanResult, yscale: str) -> None:
    h = bar_result.grasps[0].fit.history
    one = render.plot_error_history(tmp_path / "one.png", [h], yscale=yscale,  # type: ignore[arg-type]
                                    title="ISF")
    many = render.plot_error_history(tmp_path / "many.png", [h, h[:3] * [1, 2, 1, 1]],
                                     labels=["a", "b"])
    for out in (one, many):
        img = read_png(out)
        assert img.shape[:2] == (round(3.8 * 110), round(6.4 * 110))
        assert img.std() > 10.0


def test_error_history_skips_non_finite_and_empty(tmp_path: Path) -> None:
    h = np.array([[1, np.inf, 0, 0], [1, 2e-3, 10, 2], [0, 1e-3, 20, 1]])
    assert render.plot_error_history(tmp_path / "a.png", [h, np.zeros((0, 4))]).is_file()
    assert render.plot_error_history(tmp_path / "b.png", []).is_file()


def test_error_history_rejects_bad_input(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"shape \(5,\)"):
        render.plot_error_history(tmp_path / "x.png", [np.zeros(5)])
    with pytest.raises(InputError, match="labels"):
        render.plot_error_history(tmp_path / "x.png", [np.zeros((2, 4))], labels=["a", "b"])
    with pytest.raises(InputError, match="yscale"):
        render.plot_error_history(tmp_path / "x.png", [np.zeros((2, 4))],
                                  yscale="symlog")  # type: ignore[arg-type]
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------ decimation


def test_decimate_caps_faces_and_keeps_the_shape() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.02)  # 20480 faces
    v, f = render.decimate(sphere, 3000)
    assert 500 < len(f) <= 3000
    r = np.linalg.norm(v, axis=1)
    assert np.all(np.abs(r - 0.02) < 0.002)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.mean(np.einsum("ij,ij->i", n, v[f].mean(axis=1)) > 0) > 0.95  # still outward
    box = trimesh.creation.box()
    v2, f2 = render.decimate(box, 3000, split_long_edges=False)
    assert np.array_equal(f2, box.faces)
    v3, f3 = render.decimate(box, 3000)  # long box sides split for the depth sort
    assert 12 < len(f3) <= 3000
    assert np.allclose(np.max(np.abs(v3), axis=1), 0.5)  # still on the box
    t = v3[f3]
    area = np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum() / 2
    assert area == pytest.approx(box.area)


def test_import_is_light() -> None:
    code = "import sys, isfgrasp.render; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_error_history_single_empty_run(tmp_path: Path) -> None:
    assert render.plot_error_history(tmp_path / "e.png", [np.zeros((0, 4))]).is_file()


def test_a_three_finger_section_cuts_every_finger_across_the_approach() -> None:
    """A hand of three fingers is cut across its approach through the contact centre:
    every finger's patch profile shows, at the patches' own distance from the centre
    (closed form: the patch centroids' distance from the contact centre, across the
    approach), and the part's outline lies inside them."""
    from matplotlib.figure import Figure

    from isfgrasp._drawing import GraspGeometry, ObjectCache

    hand = load_gripper(builtin_gripper_path("three-finger"))
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.011)
    scene = Planner(hand, PlanConfig()).prepare(object_from_mesh(sphere))
    q = hand.lower + 0.5 * (hand.upper - hand.lower)
    T = np.eye(4)
    T[:3, 3] = -hand.contact_center(q)
    fit = FitResult(T, q, 0.0, True, 0, np.zeros((0, 4)))
    grasp = Planner(hand, PlanConfig()).evaluate(scene, T, q, fit=fit)
    geo = GraspGeometry(ObjectCache(scene, 3000), hand, grasp, 0.0015)
    a = np.asarray(hand.approach, dtype=np.float64)
    assert abs(abs(geo.section_normal @ a) - np.linalg.norm(a)) < 1e-9
    ax = Figure().add_subplot()
    render.render_section(ax, scene, hand, grasp)
    thick = [c for c in ax.collections if np.asarray(c.get_linewidth()).max() > 2.0]
    assert len(thick) == 3  # one patch profile per finger
    c = hand.contact_centroids(grasp.joints) * 1e3
    centre = c.mean(axis=0)
    across = c - centre - np.outer((c - centre) @ a, a) / (a @ a)
    expected = np.sort(np.linalg.norm(across, axis=1))
    got = np.sort([np.linalg.norm(np.concatenate(p.get_segments()).mean(axis=0))
                   for p in thick])
    assert got == pytest.approx(expected, abs=1.5)


def test_the_grasp_panel_names_the_grippers_own_axes(gripper: Gripper,
                                                     bar_scene: Scene) -> None:
    """The caption names the approach and the jaw's axis as the gripper file and the
    fingers give them (groove-r10: approach +z, fingers apart along x), and an axis off
    the frame's by its components."""
    from matplotlib.figure import Figure

    ax = Figure().add_subplot(projection="3d")
    render.render_scene(ax, bar_scene, gripper, hand_grasp(gripper, bar_scene), rank=1)
    assert any("approach +z (palm up), jaw along x;" in t.get_text() for t in ax.texts)
    assert render._axis_name(np.array([0.0, 0.6, 0.8])) == "(0.00, 0.60, 0.80)"
    assert render._axis_name(np.array([0.0, -0.02, -1.0])) == "-z"


def test_the_overview_legend_does_not_cover_the_rank_labels_on_a_table(
        tmp_path: Path, gripper: Gripper, monkeypatch: pytest.MonkeyPatch) -> None:
    # a camera's view of a 15 cm bar lying on a table (a part on a table is flat and wide):
    # the top grasps come from above, so their rank labels stand above it along the
    # approach, where the upper-left legend of the overview's panel was
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from isfgrasp.camera import orbit_camera, render_depth
    from isfgrasp.cell import CellConfig, plan_cell
    from isfgrasp.views import view_from_depth

    bar = trimesh.creation.cylinder(radius=0.009, height=0.15, sections=48)
    bar.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
    bar.apply_translation([0.0, 0.0, 0.009])
    table = trimesh.creation.box([0.4, 0.4, 0.02])
    table.apply_translation([0.0, 0.0, -0.01])
    cam = orbit_camera([0, 0, 0.01], 0.4, 45, 90.0, width=320, height=240)
    plan = plan_cell(gripper, [view_from_depth(render_depth([bar, table], cam))],
                     CellConfig(plan=PlanConfig(samples=12)))
    assert len(plan.grasps) >= 3
    axes = []
    overview = render.render_overview
    monkeypatch.setattr(render, "render_overview",
                        lambda ax, *a, **k: (axes.append(ax), overview(ax, *a, **k))[1])
    render.render_grasps(tmp_path / "g.png", plan.result, gripper, table=plan.table)
    from mpl_toolkits.mplot3d import proj3d

    ax = axes[0]
    canvas = FigureCanvasAgg(ax.figure)
    canvas.draw()
    legend = ax.get_legend().get_window_extent(canvas.get_renderer())
    # where each rank label is drawn: its 3-D position projected, in pixels
    ranks = [t for t in ax.texts if t.get_text() in ("1", "2", "3")]
    assert len(ranks) == 3
    for t in ranks:
        x, y, _ = proj3d.proj_transform(*t.get_position_3d(), ax.get_proj())
        u, v = ax.transData.transform((x, y))
        r = 0.6 * 9 * ax.figure.dpi / 72  # the circle around a 9 pt digit
        assert not legend.overlaps(type(legend).from_extents(u - r, v - r, u + r, v + r)), \
            (t.get_text(), legend, u, v)
