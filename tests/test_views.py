"""Views as cameras give them: files, frames, and preprocessing against known geometry."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from isfgrasp.camera import (
    Camera,
    DepthImage,
    look_at,
    orbit_camera,
    render_depth,
    write_view,
)
from isfgrasp.errors import ObjectFormatError
from isfgrasp.views import View, load_view, preprocess_views, view_from_depth

SPHERE_R = 0.05


def _sphere_view(eye=(0.3, 0.0, 0.2), noise=0.0, size=(320, 240), seed=0):
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=SPHERE_R)
    cam = Camera.from_fov(size[0], size[1], 40.0, look_at(eye, (0, 0, 0)))
    return view_from_depth(render_depth(sphere, cam, noise_std=noise, seed=seed))


def _plane_view(noise: float, seed: int = 0) -> View:
    plane = trimesh.Trimesh([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
                            [[0, 1, 2], [0, 2, 3]], process=False)
    cam = orbit_camera((0, 0, 0), 0.4, 60.0, 20.0, width=320, height=240)
    return view_from_depth(render_depth(plane, cam, noise_std=noise, seed=seed))


def _check_error(exc: ObjectFormatError, path: Path, field: str) -> None:
    assert exc.path == str(path)
    assert exc.field == field
    assert exc.fix


# ----------------------------------------------------------------------------- files


@pytest.mark.parametrize("suffix", [".pcd", ".ply"])
def test_organised_view_written_and_read_back_equal(tmp_path: Path, suffix: str) -> None:
    mesh = trimesh.creation.box((0.1, 0.08, 0.05))
    cam = orbit_camera((0, 0, 0), 0.4, 40.0, 25.0, width=160, height=120)
    image = render_depth(mesh, cam)
    truth = view_from_depth(image)
    assert 0 < len(truth.points) < 160 * 120  # the box does not fill the image
    path = write_view(tmp_path / f"view{suffix}", image)
    view = load_view(path)
    assert view.image_shape == (120, 160)
    np.testing.assert_array_equal(view.pixel, truth.pixel)
    np.testing.assert_allclose(view.points, truth.points, atol=1e-7)  # float32 file
    np.testing.assert_allclose(view.viewpoint, cam.position, atol=1e-7)
    np.testing.assert_allclose(view.camera2world, cam.camera2world, atol=1e-7)


@pytest.mark.parametrize("suffix", [".pcd", ".ply"])
def test_camera_frame_cloud_and_pose_give_the_world_render(tmp_path: Path, suffix: str) -> None:
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    mesh.apply_translation((0.05, -0.02, 0.04))
    cam = orbit_camera((0.05, -0.02, 0.04), 0.35, 55.0, 140.0, width=160, height=120)
    image = render_depth(mesh, cam)
    path = write_view(tmp_path / f"cam{suffix}", image, frame="camera")
    raw = load_view(path, viewpoint=(0, 0, 0))  # as stored: camera frame
    assert np.all(raw.points[:, 2] > 0.3)  # in front of the camera, along its z
    view = load_view(path, frame="camera", camera_pose=cam.camera2world)
    np.testing.assert_allclose(view.points, view_from_depth(image).points, atol=1e-7)
    np.testing.assert_allclose(view.viewpoint, cam.position, atol=1e-12)


def test_hand_written_ascii_pcd_with_nan_pixels_and_rotated_viewpoint(tmp_path: Path) -> None:
    # 3 x 2 organised cloud, two pixels without depth; sensor turned 90 deg about z
    rows = ["1 2 3", "nan nan nan", "4 5 6", "7 8 9", "10 11 12", "nan nan nan"]
    half = math.sqrt(0.5)
    path = tmp_path / "scan.pcd"
    path.write_text("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
                    f"COUNT 1 1 1\nWIDTH 3\nHEIGHT 2\nVIEWPOINT 0.5 0 1 {half} 0 0 {half}\n"
                    "POINTS 6\nDATA ascii\n" + "\n".join(rows) + "\n")
    view = load_view(path, units="mm")
    assert view.image_shape == (2, 3)
    np.testing.assert_array_equal(view.pixel, [0, 2, 3, 4])
    np.testing.assert_allclose(view.points, 0.001 * np.array(
        [[1, 2, 3], [4, 5, 6], [7, 8, 9], [10, 11, 12]]))
    np.testing.assert_allclose(view.viewpoint, [0.0005, 0.0, 0.001])
    np.testing.assert_allclose(view.camera2world[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
                               atol=1e-12)
    # the same file in the sensor's frame: the VIEWPOINT is composed with the pose
    pose = np.eye(4)
    pose[:3, 3] = (1.0, 0.0, 0.0)
    cam_view = load_view(path, units="mm", frame="camera", camera_pose=pose)
    np.testing.assert_allclose(cam_view.viewpoint, [1.0, 0.0, 0.0], atol=1e-12)


def test_unorganised_world_cloud_needs_a_viewpoint(tmp_path: Path) -> None:
    path = tmp_path / "cloud.xyz"
    np.savetxt(path, np.random.default_rng(0).random((50, 3)))
    with pytest.raises(ObjectFormatError) as err:
        load_view(path)
    _check_error(err.value, path, "viewpoint")
    view = load_view(path, viewpoint=(0.0, -1.6e-05, 0.5))
    assert view.image_shape is None and view.pixel is None
    np.testing.assert_allclose(view.viewpoint, [0.0, -1.6e-05, 0.5])


def test_a_viewpoint_given_far_from_the_files_is_used_with_a_warning(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    cam = orbit_camera((0, 0, 0), 0.4, 40.0, 25.0, width=32, height=24)
    path = write_view(tmp_path / "view.pcd",
                      render_depth(trimesh.creation.box((0.1, 0.08, 0.05)), cam))
    load_view(path, viewpoint=cam.position + 1e-4)  # the same camera, written rounded
    assert "VIEWPOINT" not in caplog.text
    other = cam.position * [-1.0, 1.0, 1.0]
    view = load_view(path, viewpoint=other)
    np.testing.assert_allclose(view.viewpoint, other)
    assert "from the file's VIEWPOINT" in caplog.text and "view.pcd" in caplog.text


# ------------------------------------------------------------------------- bad input


def test_all_nan_cloud_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "nothing.pcd"
    nan = np.full((4 * 3, 3), np.nan, dtype="<f4")
    path.write_bytes(b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                     b"WIDTH 4\nHEIGHT 3\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 12\nDATA binary\n"
                     + nan.tobytes())
    with pytest.raises(ObjectFormatError, match="all 12 points are NaN") as err:
        load_view(path)
    _check_error(err.value, path, "points")
    sky = render_depth(trimesh.creation.box((0.1, 0.1, 0.1)),
                       orbit_camera((5.0, 0, 0), 0.5, 30, 0, width=32, height=24))
    with pytest.raises(ObjectFormatError, match="no valid pixel"):
        view_from_depth(sky)


@pytest.mark.parametrize("suffix", [".pcd", ".ply"])
def test_empty_file_is_rejected(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    with pytest.raises(ObjectFormatError, match="empty") as err:
        load_view(path, viewpoint=(0, 0, 1))
    assert err.value.path == str(path) and err.value.fix
    missing = tmp_path / f"missing{suffix}"
    with pytest.raises(ObjectFormatError, match="does not exist"):
        load_view(missing, viewpoint=(0, 0, 1))


def test_cloud_without_points_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "zero.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
                    "property float y\nproperty float z\nend_header\n")
    with pytest.raises(ObjectFormatError, match="no points") as err:
        load_view(path, viewpoint=(0, 0, 1))
    _check_error(err.value, path, "points")


@pytest.mark.parametrize("viewpoint", [(1.0, 2.0), (0.0, math.nan, 1.0), "up", (1, 2, 3, 4)])
def test_bad_viewpoint_is_rejected(tmp_path: Path, viewpoint) -> None:
    path = tmp_path / "cloud.xyz"
    np.savetxt(path, np.random.default_rng(0).random((10, 3)))
    with pytest.raises(ObjectFormatError, match="3 finite numbers") as err:
        load_view(path, viewpoint=viewpoint)
    _check_error(err.value, path, "viewpoint")


@pytest.mark.parametrize("pose", [np.diag([1.0, 1.0, 2.0, 1.0]), np.eye(4)[:3],
                                  np.diag([1.0, 1.0, -1.0, 1.0]),
                                  np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0],
                                            [0, 0, 1, 1.0]]),
                                  np.full((4, 4), np.nan)])
def test_non_rigid_camera_pose_is_rejected(tmp_path: Path, pose) -> None:
    path = tmp_path / "cloud.xyz"
    np.savetxt(path, np.random.default_rng(0).random((10, 3)))
    with pytest.raises(ObjectFormatError, match="not a rigid 4x4") as err:
        load_view(path, frame="camera", camera_pose=pose)
    _check_error(err.value, path, "camera_pose")


def test_camera_frame_without_pose_and_bad_viewpoint_header(tmp_path: Path) -> None:
    path = tmp_path / "cloud.xyz"
    np.savetxt(path, np.random.default_rng(0).random((10, 3)))
    with pytest.raises(ObjectFormatError, match="needs the camera's pose") as err:
        load_view(path, frame="camera")
    _check_error(err.value, path, "camera_pose")
    pcd = tmp_path / "badvp.pcd"
    pcd.write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\n"
                   "HEIGHT 1\nVIEWPOINT 0 0 1 2 0 0 0\nPOINTS 1\nDATA ascii\n1 2 3\n")
    with pytest.raises(ObjectFormatError, match="length") as err:
        load_view(pcd)
    _check_error(err.value, pcd, "VIEWPOINT")


@pytest.mark.parametrize("frame", ["world", "camera"])
def test_a_view_in_millimetres_read_as_metres_names_the_units(tmp_path: Path,
                                                               frame: str) -> None:
    # a camera 0.4 m from a box, its file written in millimetres (the PCD VIEWPOINT too):
    # read as metres, its points lie about 400 m from the camera
    cam = orbit_camera((0, 0, 0), 0.4, 45.0, 0.0, width=64, height=48)
    image = render_depth(trimesh.creation.box((0.1, 0.1, 0.05)), cam)
    T = cam.camera2world.copy()
    T[:3, 3] *= 1000.0
    cam_mm = Camera(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, T)
    path = write_view(tmp_path / "mm.pcd",
                      DepthImage(image.depth * 1000.0, image.label, cam_mm), frame=frame)
    kw = {} if frame == "world" else {"frame": "camera", "camera_pose": cam.camera2world}
    with pytest.raises(ObjectFormatError, match="median 3.. m from the camera") as err:
        load_view(path, **kw)
    _check_error(err.value, path, "units")
    assert "--units mm" in err.value.fix
    np.testing.assert_allclose(load_view(path, units="mm", **kw).points,
                               view_from_depth(image).points, atol=1e-5)
    # a viewpoint given in metres (not scaled with the file) far from millimetre points
    # that read as metres: the fix names the viewpoint too
    with pytest.raises(ObjectFormatError, match="from the camera") as err:
        load_view(path, viewpoint=cam.position * 1000.0 + 50.0)
    _check_error(err.value, path, "units")
    assert "check the file's units" in err.value.fix and "viewpoint" in err.value.fix


# --------------------------------------------------------------------- preprocessing


def test_smoothing_reduces_noise_on_a_plane() -> None:
    noisy = _plane_view(noise=0.0005)
    near = np.linalg.norm(noisy.points[:, :2], axis=1) < 0.1  # away from the image border
    raw_rms = math.sqrt(np.mean(noisy.points[near, 2] ** 2))
    rough = preprocess_views(noisy, smooth=False, crop=((-0.1, -0.1, -1), (0.1, 0.1, 1)))
    smooth = preprocess_views(noisy, crop=((-0.1, -0.1, -1), (0.1, 0.1, 1)))
    rough_rms = math.sqrt(np.mean(rough.points[:, 2] ** 2))
    smooth_rms = math.sqrt(np.mean(smooth.points[:, 2] ** 2))
    assert rough_rms == pytest.approx(raw_rms, rel=0.15)  # thinning alone does not smooth
    assert smooth_rms < 0.6 * rough_rms  # measured 0.53 (second-order MLS, 20 neighbours)
    assert len(smooth.points) == len(rough.points)
    # normals of the plane: up, towards the camera above it; with 0.5 mm noise over
    # neighbourhoods of about 4 mm radius the PCA normal tilts by a few degrees
    assert np.median(smooth.normals[:, 2]) > math.cos(math.radians(6))
    assert np.all(smooth.normals[:, 2] > 0)
    exact = preprocess_views(_plane_view(noise=0.0))
    assert np.all(exact.normals[:, 2] > math.cos(math.radians(0.01)))


def test_sphere_normals_are_true_and_face_the_camera() -> None:
    view = _sphere_view()
    prep = preprocess_views(view)
    truth = prep.points / np.linalg.norm(prep.points, axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", truth, prep.normals), -1, 1)))
    assert np.median(angle) < 1.0
    assert np.percentile(angle, 99) < 5.0
    assert np.all(np.einsum("ij,ij->i", prep.normals, view.viewpoint - prep.points) > 0)
    # smoothing keeps a noise-free sphere's points on it: no curvature bias (a projection
    # on the local plane would pull them in by about r^2 / 4R = 0.1 mm); the mesh itself
    # lies up to 13 um inside the sphere
    radial = np.linalg.norm(prep.points, axis=1) - SPHERE_R
    assert np.percentile(np.abs(radial), 95) < 2e-5
    assert abs(np.mean(radial)) < 1.5e-5


def test_quadric_normals_stay_true_out_to_the_silhouette() -> None:
    # near a silhouette a point's neighbours lie on one side of it: their PCA plane tilts
    # toward them (measured p90 2.8 degrees on this sphere), the quadric's normal at the
    # point does not (0.08)
    view = _sphere_view()

    def rim_error(fit: str) -> float:
        prep = preprocess_views(view, normal_fit=fit)  # type: ignore[arg-type]
        truth = prep.points / np.linalg.norm(prep.points, axis=1, keepdims=True)
        ray = view.viewpoint - prep.points
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        rim = np.einsum("ij,ij->i", truth, ray) < 0.3
        assert rim.sum() > 200
        cos = np.clip(np.einsum("ij,ij->i", truth[rim], prep.normals[rim]), -1, 1)
        return float(np.percentile(np.degrees(np.arccos(cos)), 90))

    assert rim_error("quadric") < 0.5
    assert rim_error("plane") > 1.5


def test_quadric_normals_without_smoothing() -> None:
    # the quadric is fitted for its normals even when the points are not moved onto it
    # (measured p90 0.08 degrees at the rim; the PCA plane's 2.8)
    view = _sphere_view()
    prep = preprocess_views(view, smooth=False)
    truth = prep.points / np.linalg.norm(prep.points, axis=1, keepdims=True)
    ray = view.viewpoint - prep.points
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    rim = np.einsum("ij,ij->i", truth, ray) < 0.3
    cos = np.clip(np.einsum("ij,ij->i", truth[rim], prep.normals[rim]), -1, 1)
    assert np.percentile(np.degrees(np.arccos(cos)), 90) < 0.5


def test_normal_fit_chooses_the_normals_not_the_points() -> None:
    # the smoothing moves each point by its quadric height along the direction that height
    # was measured in, whichever normals are reported; on a noisy box the edges are where
    # the two normals differ most
    box = trimesh.creation.box((0.06, 0.04, 0.03))
    cam = Camera.from_fov(320, 240, 40.0, look_at((0.25, 0.1, 0.2), (0, 0, 0)))
    view = view_from_depth(render_depth(box, cam, noise_std=0.0005, seed=0))
    quadric = preprocess_views(view, normal_fit="quadric")
    plane = preprocess_views(view, normal_fit="plane")
    assert np.array_equal(quadric.points, plane.points)
    assert not np.allclose(quadric.normals, plane.normals)


def test_smoothing_reduces_noise_on_a_sphere() -> None:
    view = _sphere_view(noise=0.0005)
    rough = preprocess_views(view, smooth=False)
    smooth = preprocess_views(view)

    def rms(points: np.ndarray) -> float:
        return math.sqrt(np.mean((np.linalg.norm(points, axis=1) - SPHERE_R) ** 2))

    assert rms(smooth.points) < 0.5 * rms(rough.points)  # measured 0.15 / 0.37 mm


def test_outlier_removal_drops_far_points_and_keeps_the_surface() -> None:
    view = _sphere_view(noise=0.0002)
    rng = np.random.default_rng(7)
    far = rng.uniform(-0.2, 0.2, (300, 3))
    far = far[np.linalg.norm(far, axis=1) > SPHERE_R + 0.02]
    dirty = View(np.vstack([view.points, far]), view.viewpoint)
    clean = preprocess_views(view, outlier_k=0)
    prep = preprocess_views(dirty)
    off = np.abs(np.linalg.norm(prep.points, axis=1) - SPHERE_R) > 0.01
    assert off.sum() == 0
    assert len(prep.points) >= 0.98 * len(clean.points)


def test_two_views_fused_with_normals_toward_their_own_camera() -> None:
    a = _sphere_view(eye=(0.3, 0.0, 0.1))
    b = _sphere_view(eye=(-0.3, 0.05, 0.1))
    prep = preprocess_views([a, b])
    outward = np.einsum("ij,ij->i", prep.normals, prep.points)
    assert np.mean(outward > 0) > 0.999
    x = prep.points[:, 0]
    assert np.all(prep.view_index[x > 0.01] == 0)
    assert np.all(prep.view_index[x < -0.01] == 1)
    assert prep.points[:, 0].min() < -0.045 and prep.points[:, 0].max() > 0.045
    vps = np.stack([a.viewpoint, b.viewpoint])[prep.view_index]
    assert np.all(np.einsum("ij,ij->i", prep.normals, vps - prep.points) > 0)


def test_crop_and_spacing() -> None:
    view = _plane_view(noise=0.0)
    prep = preprocess_views(view, spacing=0.003, crop=((0, 0, -0.01), (0.05, 0.05, 0.01)))
    assert prep.points[:, :2].min() >= -1e-9 and prep.points[:, :2].max() <= 0.05 + 1e-9
    assert prep.spacing == 0.003
    # a 5 cm x 5 cm patch at 3 mm voxels: about (50 / 3)^2 points
    assert 0.8 * (50 / 3) ** 2 < len(prep.points) < 1.6 * (50 / 3) ** 2
    with pytest.raises(ObjectFormatError, match="left after cropping"):
        preprocess_views(view, crop=((5, 5, 5), (6, 6, 6)))
