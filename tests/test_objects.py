"""Tests of isfgrasp.objects: loading, units, errors, sampling and normal orientation."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
import trimesh
from pykdtree.kdtree import KDTree

from conftest import benchmark_objects_dir
from isfgrasp.errors import InputError, ObjectFormatError
from isfgrasp.objects import (
    check_scale,
    estimate_normals,
    load_object,
    object_from_mesh,
    object_from_points,
    orient_normals,
    prepare_object,
    voxel_downsample,
)

# ------------------------------------------------------------------------- builders


def sphere_points(n: int, radius: float, center: np.ndarray) -> np.ndarray:
    """``n`` points on a sphere by the Fibonacci lattice (near-uniform, deterministic)."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z**2)
    return center + radius * np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def torus_points(rng: np.random.Generator, n: int, R: float, r: float):
    """Points and outward normals of a torus around z (a non-convex closed surface)."""
    u, v = rng.random((2, n)) * 2 * np.pi
    normal = np.column_stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)])
    ring = np.column_stack([R * np.cos(u), R * np.sin(u), np.zeros(n)])
    return ring + r * normal, normal


def cube_mesh(side: float = 0.02) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(side, side, side))


def cube_face_normals(points: np.ndarray, half: float) -> np.ndarray:
    """The outward axis normal of the cube face each point lies on (exact truth)."""
    axis = np.argmax(np.abs(points), axis=1)
    truth = np.zeros_like(points)
    truth[np.arange(len(points)), axis] = np.sign(points[np.arange(len(points)), axis])
    assert np.allclose(np.abs(points).max(axis=1), half, atol=1e-9)
    return truth


def write_pcd(path: Path, fields: list[tuple[str, str, int, int]], rows: np.ndarray,
              mode: str) -> None:
    """A PCD file; ``fields`` are (name, TYPE, SIZE, COUNT); ``rows`` one column per value."""
    n = len(rows)
    header = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
              f"FIELDS {' '.join(f[0] for f in fields)}\n"
              f"SIZE {' '.join(str(f[2]) for f in fields)}\n"
              f"TYPE {' '.join(f[1] for f in fields)}\n"
              f"COUNT {' '.join(str(f[3]) for f in fields)}\n"
              f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {mode}\n")
    if mode == "ascii":
        body = "".join(" ".join(repr(float(x)) for x in row) + "\n" for row in rows).encode()
    else:
        dtype = np.dtype([(f"c{i}", f"<{t.lower()}{s}", (c,) if c > 1 else ())
                          for i, (_, t, s, c) in enumerate(fields)])
        rec = np.zeros(n, dtype=dtype)
        col = 0
        for i, (_, _, _, c) in enumerate(fields):
            rec[f"c{i}"] = rows[:, col] if c == 1 else rows[:, col:col + c]
            col += c
        body = rec.tobytes()
    path.write_bytes(header.encode() + body)


def write_ply_cloud(path: Path, points: np.ndarray, normals: np.ndarray | None,
                    binary: bool) -> None:
    names = ["x", "y", "z"] + ([] if normals is None else ["nx", "ny", "nz"])
    table = points if normals is None else np.hstack([points, normals])
    fmt = "binary_little_endian" if binary else "ascii"
    header = (f"ply\nformat {fmt} 1.0\nelement vertex {len(points)}\n"
              + "".join(f"property float {c}\n" for c in names) + "end_header\n")
    if binary:
        body = table.astype("<f4").tobytes()
    else:
        body = "".join(" ".join(f"{x:.7g}" for x in row) + "\n" for row in table).encode()
    path.write_bytes(header.encode() + body)


def benchmark_entries() -> list[dict]:
    folder = benchmark_objects_dir()
    if folder is None:
        return []
    return json.loads((folder / "objects.json").read_text())["objects"]


BENCHMARK = benchmark_entries()
needs_benchmark = pytest.mark.skipif(not BENCHMARK, reason="shared/objects is not available")


def load_benchmark(name: str, *, scaled: bool = True):
    entry = next(e for e in BENCHMARK if e["name"] == name)
    folder = benchmark_objects_dir()
    assert folder is not None
    return entry, load_object(folder / entry["file"], scale=entry["scale"] if scaled else None)


# --------------------------------------------------------------------- cloud normals


def test_sphere_cloud_normals_are_radial():
    c, r = np.array([0.1, -0.2, 0.3]), 0.02
    p = sphere_points(3000, r, c)
    n = orient_normals(p, estimate_normals(p, k=30))
    truth = (p - c) / r
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.einsum("ij,ij->i", n, truth).min() > np.cos(np.radians(2.0))


def test_orient_normals_recovers_outward_from_random_signs_on_a_torus():
    """The torus is not star-shaped about its centroid (which lies in the hole), so a
    per-point 'away from the centroid' rule would get the inner side wrong."""
    rng = np.random.default_rng(4)
    p, truth = torus_points(rng, 4000, 0.03, 0.01)
    signs = rng.choice([-1.0, 1.0], size=len(p))
    assert np.allclose(orient_normals(p, truth * signs[:, None]), truth)
    assert np.allclose(orient_normals(p, -truth), truth)  # consistent but inward


def test_orient_normals_towards_viewpoint():
    c, r = np.zeros(3), 0.02
    p = sphere_points(2000, r, c)
    p = p[p[:, 2] > 0.005]  # the cap a camera on +z sees
    n = -((p - c) / r)  # all inward
    out = orient_normals(p, n, viewpoint=np.array([0.0, 0.0, 0.5]))
    assert np.allclose(out, (p - c) / r)


def test_prepare_cloud_sphere_estimates_outward_normals():
    c, r = np.array([0.0, 0.0, 0.05]), 0.015
    obj = object_from_points(sphere_points(20000, r, c))
    prep = prepare_object(obj, spacing=0.0015)
    truth = (prep.points - c) / np.linalg.norm(prep.points - c, axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", prep.normals, truth).min() > np.cos(np.radians(5.0))


def test_prepare_cloud_keeps_given_normals_but_flips_inward_ones(caplog):
    c, r = np.zeros(3), 0.02
    p = sphere_points(4000, r, c)
    truth = (p - c) / r
    prep = prepare_object(object_from_points(p, truth))
    assert np.allclose(prep.normals, truth[voxel_downsample(p, 0.0015, truth)])
    with caplog.at_level(logging.WARNING, logger="isfgrasp.objects"):
        prep = prepare_object(object_from_points(p, -truth))
    assert "point into the object" in caplog.text
    assert np.allclose(prep.normals, truth[voxel_downsample(p, 0.0015, -truth)])


def test_prepare_cloud_reorients_given_normals_with_random_signs(caplog):
    c, r = np.zeros(3), 0.02
    p = sphere_points(4000, r, c)
    truth = (p - c) / r
    signs = np.random.default_rng(0).choice([-1.0, 1.0], size=len(p))
    with caplog.at_level(logging.WARNING, logger="isfgrasp.objects"):
        prep = prepare_object(object_from_points(p, truth * signs[:, None]))
    assert "re-orienting" in caplog.text
    assert np.einsum("ij,ij->i", prep.normals, prep.points / r).min() > 0.99


# ---------------------------------------------------------------------- mesh normals


def _check_cube(obj, half=0.01):
    prep = prepare_object(obj, spacing=0.0015)
    assert np.allclose(prep.normals, cube_face_normals(prep.points, half), atol=1e-9)
    return prep


def test_cube_mesh_normals_are_face_normals():
    prep = _check_cube(object_from_mesh(cube_mesh()))
    # every face is covered
    axis = np.argmax(np.abs(prep.normals), axis=1) * 2 + (prep.normals.sum(axis=1) > 0)
    assert set(axis) == set(range(6))


def test_inverted_cube_mesh_normals_still_point_out():
    mesh = cube_mesh()
    inverted = trimesh.Trimesh(mesh.vertices, mesh.faces[:, ::-1], process=False)
    assert inverted.volume < 0
    _check_cube(object_from_mesh(inverted))


def test_cube_with_inconsistent_winding_normals_point_out():
    mesh = cube_mesh()
    faces = mesh.faces.copy()
    faces[[0, 3, 4, 9]] = faces[[0, 3, 4, 9]][:, ::-1]
    _check_cube(object_from_mesh(trimesh.Trimesh(mesh.vertices, faces, process=False)))


def _revolved_part() -> trimesh.Trimesh:
    """A closed, non-convex turned part (so a convex hull would weigh it wrong), metres."""
    profile = np.array([[0, 0], [10, 0], [10, 5], [6, 10], [6, 30], [9, 35], [9, 40],
                        [0, 40]], float) * 1e-3
    return trimesh.creation.revolve(profile, sections=32)


def test_flipped_mixed_and_degenerate_meshes_weigh_and_sample_as_the_original():
    from isfgrasp.planner import dense_surface_samples, object_mass

    part = _revolved_part()
    assert part.is_watertight and part.volume > 0
    truth = 1000.0 * part.volume  # kg at 1000 kg/m^3, trimesh's volume of the closed mesh
    mixed = part.faces.copy()
    mixed[::2] = mixed[::2, ::-1]
    degenerate = np.vstack([part.faces, [[0, 0, 1], [2, 3, 3]]])
    ref = object_from_mesh(part)
    ref_samples = dense_surface_samples(ref.mesh, 0.002)
    for faces in (part.faces[:, ::-1], mixed, degenerate):
        obj = object_from_mesh(trimesh.Trimesh(part.vertices, faces, process=False))
        assert object_mass(obj, density=1000.0)[0] == pytest.approx(truth, rel=1e-9)
        assert np.array_equal(dense_surface_samples(obj.mesh, 0.002), ref_samples)
        assert np.array_equal(prepare_object(obj).points, prepare_object(ref).points)


def test_mesh_of_zero_area_faces_only_is_refused():
    with pytest.raises(ObjectFormatError, match="zero area"):
        object_from_mesh(trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]],
                                         process=False))


def test_open_box_normals_point_out():
    mesh = cube_mesh()
    top = mesh.face_normals[:, 2] > 0.5
    inverted_open = trimesh.Trimesh(mesh.vertices, mesh.faces[~top][:, ::-1], process=False)
    assert not inverted_open.is_watertight
    prep = _check_cube(object_from_mesh(inverted_open))
    assert not np.any(prep.normals[:, 2] > 0.5)


def test_obj_relative_indices_count_from_the_vertices_before_the_face(tmp_path):
    # a 20 x 30 x 40 box, written group by group with relative (negative) indices: each
    # index counts back from the last v / vt / vn line above the face, not from the file end
    lo = "v -10 -15 -20\nv 10 -15 -20\nv 10 15 -20\nv -10 15 -20\nvn 0 0 -1\nvt 0 0\n"
    hi = "v -10 -15 20\nv 10 -15 20\nv 10 15 20\nv -10 15 20\nvn 0 0 1\nvt 1 1\n"
    text = ("mtllib missing.mtl\no bottom\n" + lo + "f -4/-1/-1 -1/-1/-1 -2/-1/-1 -3/-1/-1\n"
            "o top\n" + hi + "f -4//-1 -3//-1 -2//-1 -1//-1\n"
            "o sides\nf 1 2 6 5\nf 4 8 7 3\nf 1 5 8 4\nf 2 3 7 6\n")
    path = tmp_path / "box.obj"
    path.write_text(text)
    mesh = load_object(path, units="mm").mesh
    assert mesh.is_watertight and mesh.volume == pytest.approx(20 * 30 * 40 * 1e-9, rel=1e-12)
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nf -1 -2 -3\n")
    with pytest.raises(ObjectFormatError, match="f line 3.*-3 but only 2 v lines"):
        load_object(bad)


def test_cloud_with_every_point_repeated_prepares_as_the_cloud():
    rng = np.random.default_rng(2)
    pts, nrm = torus_points(rng, 6000, 0.02, 0.008)
    once = prepare_object(object_from_points(pts))
    twice = prepare_object(object_from_points(np.vstack([pts, pts])))
    assert np.array_equal(twice.points, once.points)
    assert np.array_equal(twice.normals, once.normals)
    given = prepare_object(object_from_points(np.vstack([pts, pts]), np.vstack([nrm, nrm])))
    assert np.array_equal(given.points, prepare_object(object_from_points(pts, nrm)).points)


def test_stl_triangle_soup_is_merged(tmp_path):
    path = tmp_path / "cube.stl"
    cube_mesh().export(path)
    obj = load_object(path)
    assert obj.is_mesh and len(obj.points) == 8 and obj.normals is None
    _check_cube(obj)


def test_sampling_is_deterministic_and_density_does_not_depend_on_vertex_count():
    coarse = object_from_mesh(trimesh.creation.icosphere(subdivisions=1, radius=0.02))
    fine = object_from_mesh(trimesh.creation.icosphere(subdivisions=5, radius=0.02))
    a, b = prepare_object(coarse, seed=3), prepare_object(coarse, seed=3)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.normals, b.normals)
    assert not np.array_equal(a.points, prepare_object(coarse, seed=4).points)
    c = prepare_object(fine)
    ratio = len(a.points) / len(c.points)
    area_ratio = coarse.mesh.area / fine.mesh.area
    assert abs(ratio / area_ratio - 1) < 0.05


@pytest.mark.parametrize("spacing", [0.001, 0.0015, 0.003])
def test_spacing_is_respected(spacing):
    obj = object_from_mesh(trimesh.creation.icosphere(subdivisions=3, radius=0.02))
    prep = prepare_object(obj, spacing=spacing)
    d, _ = KDTree(prep.points).query(prep.points, k=2)
    assert 0.5 * spacing < np.median(d[:, 1]) < 1.5 * spacing
    # about one to two points per spacing**2 of surface
    assert 0.8 < len(prep.points) * spacing**2 / obj.mesh.area < 2.0
    # every surface point has a sample nearby
    dense, _ = trimesh.sample.sample_surface(obj.mesh, 20000, seed=1)
    gap, _ = KDTree(prep.points).query(dense, k=1)
    assert gap.max() < 1.5 * spacing


def test_voxel_downsample_keeps_both_sides_of_a_thin_wall():
    g = np.stack(np.meshgrid(np.arange(20), np.arange(20)), -1).reshape(-1, 2) * 0.0005
    front = np.column_stack([g, np.full(len(g), 0.0001)])
    back = np.column_stack([g, np.full(len(g), 0.0004)])
    p = np.vstack([front, back])
    n = np.repeat([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]], len(g), axis=0)
    plain = voxel_downsample(p, 0.0015)
    split = voxel_downsample(p, 0.0015, n)
    assert len(split) == 2 * len(plain)
    assert np.all(np.diff(split) > 0)
    assert set(n[split, 2]) == {-1.0, 1.0}


# -------------------------------------------------------------------------- benchmark


@needs_benchmark
@pytest.mark.parametrize("name", [e["name"] for e in BENCHMARK])
def test_benchmark_objects_prepare_with_outward_normals(name):
    entry, obj = load_benchmark(name)
    prep = prepare_object(obj)
    mesh = obj.mesh
    assert np.allclose(np.linalg.norm(prep.normals, axis=1), 1.0)
    dense, _ = trimesh.sample.sample_surface(mesh, 20000, seed=2)
    gap, _ = KDTree(prep.points).query(dense, k=1)
    assert np.quantile(gap, 0.999) < 1.5 * prep.spacing  # small features are covered
    if entry["watertight"]:
        pick = np.random.default_rng(0).choice(len(prep.points), size=min(1500, len(prep.points)),
                                                  replace=False)
        outside = ~mesh.contains(prep.points[pick] + 5e-4 * prep.normals[pick])
        assert outside.mean() > 0.95
    else:
        # Independent test for open meshes: rays from a sample along +n and -n; where
        # exactly one of them escapes the mesh, the normal must be on that side.
        rng = np.random.default_rng(0)
        pick = rng.choice(len(prep.points), size=400, replace=False)
        p, n = prep.points[pick], prep.normals[pick]
        front = mesh.ray.intersects_any(p + 1e-5 * n, n)
        back = mesh.ray.intersects_any(p - 1e-5 * n, -n)
        decided = front != back
        assert decided.sum() > 200
        assert (~front[decided]).mean() > 0.95


@needs_benchmark
def test_check_scale_flags_unscaled_bunny_and_suggests_cm(caplog):
    entry, raw = load_benchmark("bunny", scaled=False)
    thin = float(np.min(trimesh.bounds.oriented_bounds(raw.mesh)[1]))  # file units
    assert 0.01 <= thin * 0.01 <= 0.03  # so the file is plausibly in cm for a 1-3 cm jaw
    with caplog.at_level(logging.WARNING, logger="isfgrasp.objects"):
        text = check_scale(raw, jaw_min=0.01, jaw_max=0.03)
    assert text is not None and text in caplog.text
    assert "units are probably cm; pass --units cm or --scale 0.01" in text
    centred = raw.points - raw.points.mean(axis=0)
    box = np.ptp(centred @ np.linalg.svd(centred, full_matrices=False)[2].T, axis=0)
    assert f"object is {box.max():.3g} m across ({box.min():.3g} m at its thinnest)" in text
    _, scaled = load_benchmark("bunny")
    assert check_scale(scaled, jaw_min=0.01, jaw_max=0.03) is None


def test_check_scale_flags_metres_read_as_mm():
    obj = object_from_mesh(cube_mesh(0.02), scale=0.001)
    text = check_scale(obj, jaw_min=0.01, jaw_max=0.03)
    assert text is not None and "probably m;" in text and "--scale 1" in text


def test_check_scale_says_when_no_unit_fits():
    obj = object_from_mesh(trimesh.creation.box(extents=(0.02, 0.02, 400.0)), scale=1.0)
    assert check_scale(obj, jaw_min=0.01, jaw_max=0.03) is None  # thin enough to grasp
    big = object_from_mesh(trimesh.creation.box(extents=(3e4, 3e4, 3e4)))
    assert "check the object's units" in check_scale(big, jaw_min=0.01, jaw_max=0.03)


# --------------------------------------------------------------------- formats, units


@pytest.mark.parametrize(("kwargs", "factor"), [
    ({}, 1.0), ({"units": "m"}, 1.0), ({"units": "cm"}, 0.01), ({"units": "mm"}, 0.001),
    ({"scale": 0.5}, 0.5)])
@pytest.mark.parametrize("suffix", [".stl", ".obj", ".ply", ".off", ".glb"])
def test_mesh_formats_and_units(tmp_path, suffix, kwargs, factor):
    mesh = cube_mesh(20.0)  # 20 file units
    path = tmp_path / f"cube{suffix}"
    mesh.export(path)
    obj = load_object(path, **kwargs)
    assert obj.is_mesh and obj.path == path and obj.scale == factor
    assert np.allclose(obj.mesh.extents, 20.0 * factor)
    assert np.allclose(np.ptp(obj.points, axis=0), 20.0 * factor)


def test_glb_scene_is_concatenated(tmp_path):
    a = cube_mesh()
    b = trimesh.creation.icosphere(radius=0.01)
    b.apply_translation([0.05, 0, 0])
    trimesh.Scene([a, b]).export(tmp_path / "scene.glb")
    obj = load_object(tmp_path / "scene.glb")
    assert len(obj.mesh.faces) == len(a.faces) + len(b.faces)


@pytest.mark.parametrize("mode", ["ascii", "binary"])
def test_pcd_round_trip(tmp_path, mode):
    rng = np.random.default_rng(1)
    p = rng.normal(size=(50, 3))
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    rgb = rng.integers(0, 2**24, size=(50, 1)).astype(np.float64)
    hist = rng.random((50, 2))
    fields = [("x", "F", 4, 1), ("y", "F", 4, 1), ("z", "F", 4, 1), ("rgb", "U", 4, 1),
              ("normal_x", "F", 8, 1), ("normal_y", "F", 8, 1), ("normal_z", "F", 8, 1),
              ("_", "F", 4, 2), ("curvature", "F", 4, 1)]
    rows = np.hstack([p, rgb, n, hist, rng.random((50, 1))])
    path = tmp_path / "cloud.pcd"
    write_pcd(path, fields, rows, mode)
    obj = load_object(path, units="mm")
    assert not obj.is_mesh and obj.mesh is None
    assert np.allclose(obj.points, p.astype(np.float32) * 0.001)
    assert np.allclose(obj.normals, n, atol=1e-6)
    # without normals
    write_pcd(path, fields[:3], p, mode)
    obj = load_object(path)
    assert obj.normals is None and np.allclose(obj.points, p.astype(np.float32))


@pytest.mark.parametrize("binary", [False, True])
def test_ply_cloud_with_normals(tmp_path, binary):
    p = sphere_points(100, 1.0, np.zeros(3))
    path = tmp_path / "cloud.ply"
    write_ply_cloud(path, p, -p, binary)
    obj = load_object(path, units="cm")
    assert not obj.is_mesh
    assert np.allclose(obj.points, p * 0.01, atol=1e-8)
    assert np.allclose(obj.normals, -p, atol=1e-6)
    write_ply_cloud(path, p, None, binary)
    assert load_object(path).normals is None


def test_xyz_txt_and_npy(tmp_path):
    p = sphere_points(30, 1.0, np.zeros(3))
    (tmp_path / "a.xyz").write_text("# x y z\n" + "".join(f"{a} {b} {c}\n" for a, b, c in p))
    (tmp_path / "b.txt").write_text(
        "".join(f"{a},{b},{c},{a},{b},{c}\n" for a, b, c in p))
    np.save(tmp_path / "c.npy", np.hstack([p, 2 * p]))
    np.save(tmp_path / "d.npy", p)
    a = load_object(tmp_path / "a.xyz", units="mm")
    assert np.allclose(a.points, p * 0.001) and a.normals is None
    b = load_object(tmp_path / "b.txt")
    assert np.allclose(b.normals, p)
    c = load_object(tmp_path / "c.npy", scale=2.0)
    assert np.allclose(c.points, 2 * p) and np.allclose(c.normals, p)  # normalised
    assert load_object(tmp_path / "d.npy").normals is None


# ------------------------------------------------------------------------------ errors


def test_error_missing_file_and_directory(tmp_path):
    with pytest.raises(ObjectFormatError, match=r"nope\.ply: the file does not exist.*Fix"):
        load_object(tmp_path / "nope.ply")
    with pytest.raises(ObjectFormatError, match="is a directory"):
        load_object(tmp_path)


def test_error_unknown_extension(tmp_path):
    (tmp_path / "x.fbx").write_text("")
    with pytest.raises(ObjectFormatError, match=r"unknown file type '\.fbx'.*\.pcd"):
        load_object(tmp_path / "x.fbx")


@pytest.mark.parametrize("name", ["bad.ply", "bad.glb", "bad.off"])
def test_error_unreadable_mesh(tmp_path, name):
    (tmp_path / name).write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float "
                                  b"x\nend_header\n1\n" if name.endswith("ply") else b"\x00junk")
    with pytest.raises(ObjectFormatError, match=rf"{name}: .*(cannot read|has none)"):
        load_object(tmp_path / name)


def test_error_mesh_format_without_faces(tmp_path):
    (tmp_path / "v.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(ObjectFormatError,
                       match=r"v\.obj: faces: \.obj is a mesh format but the file has no faces"):
        load_object(tmp_path / "v.obj")
    with pytest.raises(ObjectFormatError, match="faces: the mesh has no faces"):
        object_from_mesh(trimesh.Trimesh(np.eye(3), np.zeros((0, 3), dtype=int)))


def test_error_empty_cloud(tmp_path):
    (tmp_path / "e.xyz").write_text("# nothing\n")
    np.save(tmp_path / "e.npy", np.zeros((0, 3)))
    for name in ("e.xyz", "e.npy"):
        with pytest.raises(ObjectFormatError, match=rf"{name}: points: the point cloud is empty"):
            load_object(tmp_path / name)
    write_pcd(tmp_path / "e.pcd", [("x", "F", 4, 1), ("y", "F", 4, 1), ("z", "F", 4, 1)],
              np.zeros((0, 3)), "binary")
    with pytest.raises(ObjectFormatError, match="empty"):
        load_object(tmp_path / "e.pcd")


def test_error_nan_and_inf_coordinates(tmp_path):
    p = np.zeros((10, 3))
    p[4, 1] = np.nan
    p[7, 0] = np.inf
    np.save(tmp_path / "n.npy", p)
    with pytest.raises(ObjectFormatError,
                       match=r"n\.npy: points: 2 of 10 rows are NaN or infinite \(the first at "
                             r"index 4\)"):
        load_object(tmp_path / "n.npy")
    mesh = cube_mesh()
    v = mesh.vertices.copy()
    v[3] = np.nan
    with pytest.raises(ObjectFormatError, match=r"vertices: 1 of 8 rows .* index 3"):
        object_from_mesh(trimesh.Trimesh(v, mesh.faces, process=False))


@pytest.mark.parametrize("scale", [0.0, -1.0, float("nan"), float("inf"), "abc"])
def test_error_bad_scale(tmp_path, scale):
    path = tmp_path / "c.stl"
    cube_mesh().export(path)
    with pytest.raises(ObjectFormatError, match="scale: scale=.* is not a positive finite"):
        load_object(path, scale=scale)
    with pytest.raises(ObjectFormatError, match="not a positive finite"):
        object_from_points(np.zeros((3, 3)), scale=scale)


def test_error_units(tmp_path):
    path = tmp_path / "c.stl"
    cube_mesh().export(path)
    with pytest.raises(ObjectFormatError, match="units: both scale=0.001 and units='mm'"):
        load_object(path, scale=0.001, units="mm")
    with pytest.raises(ObjectFormatError, match="units='inch' is not one of m, cm, mm"):
        load_object(path, units="inch")  # type: ignore[arg-type]


def test_error_normals_shape_and_length(tmp_path):
    p = np.ones((5, 3))
    with pytest.raises(ObjectFormatError, match=r"normals: normals have shape \(4, 3\)"):
        object_from_points(p, np.ones((4, 3)))
    with pytest.raises(ObjectFormatError, match=r"normals have shape \(5, 2\), expected"):
        object_from_points(p, np.ones((5, 2)))
    n = np.ones((5, 3))
    n[[2, 3]] = 0
    with pytest.raises(ObjectFormatError, match=r"2 normals have zero length \(the first at "
                                                r"index 2\)"):
        object_from_points(p, n)
    np.save(tmp_path / "z.npy", np.hstack([p, n]))
    with pytest.raises(ObjectFormatError, match=r"z\.npy: normals: .*zero length"):
        load_object(tmp_path / "z.npy")


def test_error_points_shape():
    with pytest.raises(ObjectFormatError, match=r"points have shape \(4, 2\)"):
        object_from_points(np.ones((4, 2)))


def test_error_columns(tmp_path):
    (tmp_path / "four.xyz").write_text("1 2 3 4\n5 6 7 8\n")
    with pytest.raises(ObjectFormatError, match=r"columns: found 4 columns"):
        load_object(tmp_path / "four.xyz")
    (tmp_path / "rgb.xyz").write_text("1 2 3 255 0 0\n5 6 7 0 255 0\n")
    with pytest.raises(ObjectFormatError, match="median length 255, so they are not normals"):
        load_object(tmp_path / "rgb.xyz")
    (tmp_path / "ragged.txt").write_text("1 2 3\n4 5\n")
    with pytest.raises(ObjectFormatError, match="cannot be parsed"):
        load_object(tmp_path / "ragged.txt")


def test_error_pcd(tmp_path):
    xyz = [("x", "F", 4, 1), ("y", "F", 4, 1), ("z", "F", 4, 1)]
    path = tmp_path / "c.pcd"
    write_pcd(path, xyz, np.ones((4, 3)), "binary_compressed")
    with pytest.raises(ObjectFormatError, match="DATA: DATA binary_compressed is not "
                                                "supported.*pcl_convert_pcd_ascii_binary"):
        load_object(path)
    write_pcd(path, xyz, np.ones((4, 3)), "binary")
    path.write_bytes(path.read_bytes()[:-5])
    with pytest.raises(ObjectFormatError, match="truncated"):
        load_object(path)
    write_pcd(path, xyz[:2], np.ones((4, 2)), "ascii")
    with pytest.raises(ObjectFormatError, match="FIELDS: FIELDS is x y, without 'z'"):
        load_object(path)
    write_pcd(path, [*xyz, ("normal_x", "F", 4, 1)], np.ones((4, 4)), "ascii")
    with pytest.raises(ObjectFormatError, match="some but not all"):
        load_object(path)
    path.write_text("VERSION 0.7\nFIELDS x y z\n")
    with pytest.raises(ObjectFormatError, match="no DATA line"):
        load_object(path)


def test_error_mesh_inputs():
    mesh = cube_mesh()
    with pytest.raises(ObjectFormatError, match="face indices run from 0 to 8 but there are 8"):
        object_from_mesh(trimesh.Trimesh(mesh.vertices, np.where(mesh.faces == 7, 8,
                                                                 mesh.faces), process=False))
    with pytest.raises(ObjectFormatError, match="expected a trimesh.Trimesh, got PointCloud"):
        object_from_mesh(trimesh.PointCloud(mesh.vertices))  # type: ignore[arg-type]


def test_error_prepare_arguments():
    obj = object_from_mesh(cube_mesh())
    with pytest.raises(ObjectFormatError, match="spacing: spacing=0.0 is not a positive"):
        prepare_object(obj, spacing=0.0)
    with pytest.raises(ObjectFormatError, match="viewpoint: viewpoint"):
        prepare_object(obj, viewpoint=np.zeros(2))
    with pytest.raises(ObjectFormatError, match="k_normals=2 is below 3"):
        prepare_object(obj, k_normals=2)
    huge = object_from_mesh(cube_mesh(), scale=100.0)
    with pytest.raises(ObjectFormatError, match="samples.*check the units"):
        prepare_object(huge)


def test_ply_with_empty_face_element_and_pcl_normal_names_is_a_cloud(tmp_path):
    p = sphere_points(20, 1.0, np.zeros(3))
    header = ("ply\nformat ascii 1.0\nelement vertex 20\nproperty float x\nproperty float y\n"
              "property float z\nproperty float normal_x\nproperty float normal_y\n"
              "property float normal_z\nelement face 0\nproperty list uchar int "
              "vertex_indices\nend_header\n")
    body = "".join(" ".join(f"{x:.7g}" for x in row) + "\n" for row in np.hstack([p, p]))
    (tmp_path / "c.ply").write_text(header + body)
    obj = load_object(tmp_path / "c.ply")
    assert not obj.is_mesh and np.allclose(obj.normals, p, atol=1e-6)


def test_error_check_scale_jaw():
    obj = object_from_mesh(cube_mesh())
    with pytest.raises(InputError, match="jaw range 0.03-0.01 m is not 0 <= min <= max"):
        check_scale(obj, jaw_min=0.03, jaw_max=0.01)
    with pytest.raises(InputError, match="jaw range"):
        check_scale(obj, jaw_min=0.0, jaw_max=0.0)


@needs_benchmark
def test_check_scale_accepts_a_jaw_that_closes_fully():
    _, raw = load_benchmark("bunny", scaled=False)
    text = check_scale(raw, jaw_min=0.0, jaw_max=0.03)
    assert text is not None and "probably cm" in text
