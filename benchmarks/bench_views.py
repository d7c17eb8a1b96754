"""Benchmark: rendering and preprocessing camera views of the shared objects on a table.

Each shared object rests on a table (its thinnest oriented-bounding-box axis vertical) and
is seen by one synthetic camera (``isfgrasp.camera``: 60 degree field of view, 0.4 m away,
45 degrees elevation, 0.5 mm Gaussian depth noise, the benchmark's setting). Writes

- ``benchmarks/results/views.md`` and ``views.json``: time of ``preprocess_views`` (and of
  its stages) against cloud size on one object, the same view rendered at 164x122,
  366x274 and 640x480 pixels (about 20k, 100k and 300k points); then every object at
  640x480: points before/after, render and preprocessing time, and the quality of the
  result against the true mesh (RMS distance of the points to the surface before and
  after smoothing, normal error).

Times are the best of ``--repeats`` runs, both CPU time of the process (``process_time``,
the one-core figure) and wall time, with one thread (numba, OpenMP, BLAS) and the load
average beside them. Usage: ``python benchmarks/bench_views.py [--shared ../shared]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from isfgrasp._cloud_kernels import local_surfaces  # noqa: E402
from isfgrasp.camera import orbit_camera, render_depth  # noqa: E402
from isfgrasp.objects import _outward_faces, voxel_downsample  # noqa: E402
from isfgrasp.views import neighbours, preprocess_views, view_from_depth  # noqa: E402

HERE = Path(__file__).resolve().parent
SIZES = ((164, 122), (366, 274), (640, 480))
NOISE = 0.0005
SPACING = 0.0015


def resting_mesh(path: Path, scale: float) -> trimesh.Trimesh:
    """The mesh in metres, its oriented bounding box axis-aligned with the thinnest side
    vertical, centred over the origin and standing on ``z = 0``; faces wound outward as
    the planner winds them (some shared meshes are wound inward)."""
    mesh = trimesh.load(path, force="mesh", process=True)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    mesh = trimesh.Trimesh(v, _outward_faces(v, np.asarray(mesh.faces, dtype=np.int64)),
                           process=False)
    mesh.apply_scale(scale)
    mesh.apply_obb()
    ext = mesh.extents
    order = np.argsort(ext)[::-1]  # longest along x, thinnest along z
    R = np.eye(4)
    R[:3, :3] = np.eye(3)[order]
    if np.linalg.det(R[:3, :3]) < 0:
        R[2, :3] *= -1
    mesh.apply_transform(R)
    lo, hi = mesh.bounds
    mesh.apply_translation((-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]))
    return mesh


def table_mesh() -> trimesh.Trimesh:
    table = trimesh.creation.box((0.8, 0.8, 0.02))
    table.apply_translation((0, 0, -0.01))
    return table


def best_of(fn, repeats: int):  # type: ignore[no-untyped-def]
    cpu, wall, out = np.inf, np.inf, None
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        cpu = min(cpu, time.process_time() - c0)
        wall = min(wall, time.perf_counter() - w0)
    return out, cpu, wall


def stage_times(points: np.ndarray, repeats: int) -> dict[str, float]:
    """CPU seconds of the stages of preprocess_views on one view's points."""
    keep, c_vox, _ = best_of(lambda: voxel_downsample(points, SPACING), repeats)
    p = np.ascontiguousarray(points[keep])
    (idx, dist), c_nb, _ = best_of(lambda: neighbours(p, 3 * SPACING, 21), repeats)
    ok = np.ones(len(p), dtype=bool)
    _, c_fit, _ = best_of(lambda: local_surfaces(p, idx, dist, ok, 2.0, True), repeats)
    return {"voxel_s": c_vox, "neighbours_s": c_nb, "surfaces_s": c_fit}


def quality(mesh: trimesh.Trimesh, raw: np.ndarray, prep, rng) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """Distances to the true object surface (points within 3 mm of it) before and after,
    normal error against the nearest face, and the table's points against z = 0."""
    def near(points: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        box = (points >= mesh.bounds[0] - 0.004).all(1) & (points <= mesh.bounds[1] + 0.004).all(1)
        cand = points[box & (points[:, 2] > 0.004)]
        cand = cand[rng.permutation(len(cand))[:n]]
        closest, d, tri = trimesh.proximity.closest_point(mesh, cand)
        keep = d < 0.003
        return cand[keep], d[keep], tri[keep]

    _, d_raw, _ = near(raw, 3000)
    sub = rng.permutation(len(prep.points))
    pts = prep.points[sub]
    box = (pts >= mesh.bounds[0] - 0.004).all(1) & (pts <= mesh.bounds[1] + 0.004).all(1)
    sel = sub[box & (pts[:, 2] > 0.004)][:3000]
    _, d_prep, tri = trimesh.proximity.closest_point(mesh, prep.points[sel])
    on = d_prep < 0.003
    cosang = np.einsum("ij,ij->i", prep.normals[sel][on], mesh.face_normals[tri[on]])
    angle = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
    table_raw = raw[(raw[:, 2] < 0.003) & (np.abs(raw[:, 0]) > mesh.bounds[1][0] + 0.01)]
    table_prep = prep.points[(prep.points[:, 2] < 0.003)
                             & (np.abs(prep.points[:, 0]) > mesh.bounds[1][0] + 0.01)]
    return {
        "object_rms_raw_mm": float(np.sqrt(np.mean(d_raw**2)) * 1e3),
        "object_rms_prepared_mm": float(np.sqrt(np.mean(d_prep[on] ** 2)) * 1e3),
        "normal_error_median_deg": float(np.median(angle)),
        "normal_error_p90_deg": float(np.percentile(angle, 90)),
        "normals_flipped_pct": float(100 * np.mean(angle > 90)),
        "table_rms_raw_mm": float(np.sqrt(np.mean(table_raw[:, 2] ** 2)) * 1e3),
        "table_rms_prepared_mm": float(np.sqrt(np.mean(table_prep[:, 2] ** 2)) * 1e3),
    }


def cylinder_check() -> dict[str, float]:
    """Quality against analytic truth: a cylinder of radius 10 mm lying on the table (its
    axis along x), the same camera and noise; normals against the exact radial direction,
    points against the exact radius (the middle 10 cm, away from the caps)."""
    R = 0.01
    cyl = trimesh.creation.cylinder(radius=R, height=0.12, sections=256)
    cyl.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    cyl.apply_translation((0, 0, R))
    cam = orbit_camera((0, 0, 0.01), 0.4, 45.0, 30.0)
    view = view_from_depth(render_depth(cyl, cam, noise_std=NOISE))
    out: dict[str, float] = {}
    for smooth in (False, True):
        prep = preprocess_views(view, smooth=smooth)
        P = prep.points
        core = np.abs(P[:, 0]) < 0.05
        radial = P[core][:, 1:] - [0.0, R]
        r = np.linalg.norm(radial, axis=1)
        truth = np.column_stack([np.zeros(len(r)), radial / r[:, None]])
        angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", prep.normals[core], truth),
                                             -1, 1)))
        key = "prepared" if smooth else "raw"
        out[f"radial_rms_{key}_mm"] = float(np.sqrt(np.mean((r - R) ** 2)) * 1e3)
        out["normal_error_median_deg"] = float(np.median(angle))
        out["normal_error_p90_deg"] = float(np.percentile(angle, 90))
        out["normals_flipped_pct"] = float(100 * np.mean(angle > 90))
    return out


def load() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        one, five, fifteen = os.getloadavg()
        return f"load average: {one:.2f}, {five:.2f}, {fifteen:.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=HERE.parent.parent / "shared")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--size-object", default="phillips_screwdriver")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args(argv)
    spec = json.loads((args.shared / "objects" / "objects.json").read_text())
    objects = {o["name"]: o for o in spec["objects"]}
    rng = np.random.default_rng(0)
    load_start = load()
    table = table_mesh()

    def scene(name: str) -> trimesh.Trimesh:
        o = objects[name]
        return resting_mesh(args.shared / "objects" / o["file"], o["scale"])

    warm = view_from_depth(render_depth([scene(args.size_object), table],
                                        orbit_camera((0, 0, 0), 0.4, 45, 0, 64, 48)))
    preprocess_views(warm)  # compile / load the numba kernels before timing

    sizes = []
    mesh = scene(args.size_object)
    for w, h in SIZES:
        cam = orbit_camera((0, 0, 0.01), 0.4, 45.0, 30.0, width=w, height=h)
        image, c_render, w_render = best_of(
            lambda cam=cam: render_depth([mesh, table], cam, noise_std=NOISE), args.repeats)
        view = view_from_depth(image)
        prep, c_prep, w_prep = best_of(lambda view=view: preprocess_views(view), args.repeats)
        row = {"width": w, "height": h, "points": len(view.points),
               "prepared_points": len(prep.points), "render_cpu_s": c_render,
               "render_wall_s": w_render, "preprocess_cpu_s": c_prep,
               "preprocess_wall_s": w_prep, **stage_times(view.points, args.repeats)}
        sizes.append(row)
        print(row, flush=True)

    per_object = []
    for name in objects:
        mesh = scene(name)
        cam = orbit_camera((0, 0, 0.01), 0.4, 45.0, 30.0)
        image, c_render, w_render = best_of(
            lambda cam=cam, mesh=mesh: render_depth([mesh, table], cam, noise_std=NOISE),
            args.repeats)
        view = view_from_depth(image)
        prep, c_prep, w_prep = best_of(lambda view=view: preprocess_views(view), args.repeats)
        row = {"object": name, "points": len(view.points),
               "object_pixels": int((image.label == 0).sum()),
               "prepared_points": len(prep.points), "render_cpu_s": c_render,
               "render_wall_s": w_render, "preprocess_cpu_s": c_prep,
               "preprocess_wall_s": w_prep, **quality(mesh, view.points, prep, rng)}
        per_object.append(row)
        print(row, flush=True)

    cylinder = cylinder_check()
    print(cylinder, flush=True)
    load_end = load()
    meta = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "python": sys.version.split()[0], "machine": platform.machine(),
            "cpus": os.cpu_count(), "load_start": load_start, "load_end": load_end,
            "threads": 1, "repeats": args.repeats, "noise_std_m": NOISE, "spacing_m": SPACING,
            "camera": "60 deg fov, 0.4 m, elevation 45 deg, azimuth 30 deg"}
    args.out.mkdir(parents=True, exist_ok=True)
    doc = {"meta": meta, "sizes": sizes, "objects": per_object, "cylinder": cylinder}
    (args.out / "views.json").write_text(json.dumps(doc, indent=1) + "\n")
    lines = [
        "# Camera views: rendering and preprocessing",
        "",
        f"{meta['date']}, Python {meta['python']}, {meta['machine']}, {meta['cpus']} cores "
        f"shared with other jobs, one thread; best of {args.repeats} runs. CPU = process time "
        "(the one-core figure), wall = elapsed.",
        f"Load at start: `{load_start}`; at end: `{load_end}`.",
        "",
        f"Scene: the object resting on a table, one camera ({meta['camera']}), "
        f"{NOISE * 1e3:g} mm depth noise; preprocess_views defaults (voxel {SPACING * 1e3:g} mm, "
        "outliers 16 / 2.0 std, second-order MLS smoothing, 20-neighbour normals).",
        "",
        f"## Preprocessing time against cloud size ({args.size_object})",
        "",
        "| pixels | points | after | render CPU / wall (s) | preprocess CPU / wall (s) "
        "| voxel | neighbours | surfaces (CPU s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in sizes:
        lines.append(f"| {r['width']}x{r['height']} | {r['points']} | {r['prepared_points']} | "
                     f"{r['render_cpu_s']:.3f} / {r['render_wall_s']:.3f} | "
                     f"{r['preprocess_cpu_s']:.3f} / {r['preprocess_wall_s']:.3f} | "
                     f"{r['voxel_s']:.3f} | {r['neighbours_s']:.3f} | {r['surfaces_s']:.3f} |")
    lines += [
        "",
        "## Every shared object at 640x480",
        "",
        "| object | points | object pixels | after | render CPU (s) | preprocess CPU / wall (s) "
        "| object RMS raw -> prepared (mm) | normal error median / p90 (deg) | flipped % "
        "| table RMS raw -> prepared (mm) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in per_object:
        lines.append(
            f"| {r['object']} | {r['points']} | {r['object_pixels']} | {r['prepared_points']} | "
            f"{r['render_cpu_s']:.3f} | {r['preprocess_cpu_s']:.3f} / "
            f"{r['preprocess_wall_s']:.3f} | {r['object_rms_raw_mm']:.3f} -> "
            f"{r['object_rms_prepared_mm']:.3f} | {r['normal_error_median_deg']:.1f} / "
            f"{r['normal_error_p90_deg']:.1f} | {r['normals_flipped_pct']:.1f} | "
            f"{r['table_rms_raw_mm']:.3f} -> {r['table_rms_prepared_mm']:.3f} |")
    c = cylinder
    lines += [
        "",
        "Object figures are against the true mesh: distance of points within 3 mm of it "
        "(higher than 4 mm above the table) to the surface, and the angle of each normal to the "
        "nearest face's normal (on these scanned meshes that includes detail finer than the "
        "20-neighbour scale, about 4 mm). Against analytic truth, a 10 mm radius cylinder "
        "lying on the table in the same view: radial RMS "
        f"{c['radial_rms_raw_mm']:.3f} mm raw -> {c['radial_rms_prepared_mm']:.3f} mm "
        f"prepared, normal error median {c['normal_error_median_deg']:.1f} deg, p90 "
        f"{c['normal_error_p90_deg']:.1f} deg, {c['normals_flipped_pct']:.1f} % flipped.",
    ]
    cpu = sorted(r["preprocess_cpu_s"] for r in per_object)
    lines += ["", f"Median preprocessing of a 640x480 view: {np.median(cpu):.3f} s CPU "
              f"(max {cpu[-1]:.3f} s); target 0.5 s on one core.", ""]
    (args.out / "views.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
