"""Batch planning on a real Dask LocalCluster, the crash-safe store, the family report and
the finger design search."""

from __future__ import annotations

import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from isfgrasp.batch import BatchSettings, gripper_digest, part_digest, run_batch
from isfgrasp.builtin import builtin_gripper_path
from isfgrasp.cli import main
from isfgrasp.objects import load_object
from isfgrasp.planner import PlanConfig, Planner
from isfgrasp.store import GraspRow, PairKey, PairRecord, Store

distributed = pytest.importorskip("distributed")

REPO = Path(__file__).resolve().parents[1]
SETTINGS = BatchSettings(samples=8, seed=0)


def _cylinder(path: Path, radius: float, height: float = 0.04) -> Path:
    trimesh.creation.cylinder(radius=radius, height=height, sections=64).export(path)
    return path


@pytest.fixture(scope="module")
def client():
    """A LocalCluster of 2 single-threaded worker processes."""
    from isfgrasp.batch import local_cluster

    cluster = local_cluster(2)
    c = distributed.Client(cluster)
    c.wait_for_workers(2, timeout=120)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def parts(tmp_path_factory) -> list[Path]:
    d = tmp_path_factory.mktemp("parts")
    out = [_cylinder(d / "cyl8.stl", 0.008), _cylinder(d / "cyl10.stl", 0.010)]
    trimesh.creation.box(extents=(0.016, 0.016, 0.03)).export(d / "box16.stl")
    out.append(d / "box16.stl")
    (d / "broken.stl").write_text("solid nothing\nendsolid\n")
    out += [d / "broken.stl", d / "missing.stl"]
    return out


@pytest.fixture(scope="module")
def batch_store(client, parts, tmp_path_factory) -> Path:
    store = tmp_path_factory.mktemp("store") / "family.sqlite"
    res = run_batch(parts, ["groove-r10", "flat"], store, SETTINGS, client=client)
    assert (res.submitted, res.skipped, res.ok, res.failed) == (10, 0, 6, 4)
    return store


def _rows(store: Path) -> list[dict]:
    with Store(store, readonly=True) as st:
        return st.pairs()


# --------------------------------------------------------------------------- the engine


def test_two_worker_cluster_plans_every_pair_and_records_failures(client, batch_store, parts):
    rows = _rows(batch_store)
    assert len(rows) == 10
    by = {(r["part_name"], r["gripper"]): r for r in rows}
    for g in ("groove-r10", "flat"):
        for bad in ("broken.stl", "missing.stl"):
            r = by[(bad, g)]
            assert r["status"] == "failed" and bad in r["error"]
            assert "ObjectFormatError" in r["error"]
        for good in ("cyl8.stl", "cyl10.stl", "box16.stl"):
            assert by[(good, g)]["status"] == "ok", by[(good, g)]["error"]
    # both workers of the cluster took pairs, and each loaded each gripper only once
    workers = set(client.scheduler_info()["workers"])
    used = {r["worker"] for r in rows}
    assert used <= workers and len(used) == 2
    for w in used:
        for g in ("groove-r10", "flat"):
            mine = [r for r in rows if r["worker"] == w and r["gripper"] == g]
            loads = [r for r in mine if r["summary"].get("gripper_cached") is False]
            assert len(mine) == 0 or len(loads) == 1, (w, g, [r["summary"] for r in mine])


def test_pair_result_is_the_planner_result(batch_store, parts):
    """A pair planned on a worker equals the same plan run here with the same settings."""
    from isfgrasp.cli import resolve_gripper

    gripper, _ = resolve_gripper("groove-r10")
    planner = Planner(gripper, PlanConfig(samples=SETTINGS.samples, seed=SETTINGS.seed))
    result = planner.plan(load_object(parts[0]))
    row = next(r for r in _rows(batch_store)
               if r["part_name"] == "cyl8.stl" and r["gripper"] == "groove-r10")
    assert row["executable"] == len(result.grasps) > 0
    assert row["best_fit_error_mm"] == pytest.approx(
        min(g.fit_error for g in result.grasps) * 1e3, rel=1e-9)
    with Store(batch_store, readonly=True) as st:
        grasps = st.grasps(row["id"])
    top = result.grasps[0]
    assert np.allclose(json.loads(grasps[0]["pose_json"]), top.gripper2object, atol=1e-12)


def test_resume_skips_stored_pairs_without_a_cluster(batch_store, parts, tmp_path):
    store = tmp_path / "copy.sqlite"
    shutil.copy(batch_store, store)
    before = [(r["id"], r["part_digest"], r["gripper_digest"]) for r in _rows(store)]
    # no client given and nothing to do: no cluster is started
    res = run_batch(parts, ["groove-r10", "flat"], store, SETTINGS)
    assert (res.submitted, res.skipped, res.ok, res.failed) == (0, 10, 0, 0)
    assert [(r["id"], r["part_digest"], r["gripper_digest"]) for r in _rows(store)] == before


def test_retry_failed_plans_failed_pairs_again(client, batch_store, parts, tmp_path):
    store = tmp_path / "copy.sqlite"
    shutil.copy(batch_store, store)
    # through the scheduler's address, as with --scheduler tcp://host:8786
    res = run_batch(parts, ["flat"], store, SETTINGS, scheduler=client.scheduler.address,
                    retry_failed=True)
    assert (res.submitted, res.skipped, res.failed) == (2, 3, 2)
    rows = _rows(store)
    assert len(rows) == 10
    before = max(r["finished_at"] for r in _rows(batch_store))
    again = {(r["part_name"], r["gripper"]) for r in rows if r["finished_at"] > before}
    assert again == {("broken.stl", "flat"), ("missing.stl", "flat")}


def test_digests_follow_content(tmp_path, parts):
    a = parts[0]
    b = tmp_path / "same.stl"
    shutil.copy(a, b)
    assert part_digest(a) == part_digest(b) != part_digest(parts[1])
    src = builtin_gripper_path("flat").parent
    pkg = tmp_path / "pkg"
    shutil.copytree(src, pkg)
    toml = next(pkg.glob("*.gripper.toml"))
    d0, _ = gripper_digest(str(toml))
    assert d0 == gripper_digest("flat")[0]
    mesh = next((pkg / "meshes").glob("*finger*.stl"))
    m = trimesh.load(mesh)
    m.apply_translation([0.0, 0.0, 1e-4])
    m.export(mesh)
    assert gripper_digest(str(toml))[0] != d0
    assert SETTINGS.digest() != BatchSettings(samples=9).digest()


# --------------------------------------------------------------------------- the store


def _record(key: PairKey, ranks: tuple[int, ...] = (1,)) -> PairRecord:
    grasps = tuple(GraspRow(rank=k, executable=True, collision_free=True, fit_error_mm=0.1,
                            coverage_min=0.5, hold_force_n=1.0, width_m=0.02,
                            pose=np.eye(4).tolist(), joints={"j": 0.01},
                            coverage={"a": 0.5, "b": 0.6}) for k in ranks)
    return PairRecord(key=key, part_path="/p.stl", part_name="p.stl", gripper="g",
                      gripper_spec="g.gripper.toml", status="ok",
                      summary={"executable": len(ranks)}, grasps=grasps)


def test_store_unique_key_and_atomic_pair(tmp_path):
    path = tmp_path / "s.sqlite"
    with Store(path) as st:
        st.add_settings("s1", {"samples": 1})
        k = PairKey("p1", "g1", "s1")
        assert st.write_pair(_record(k, (1, 2))) is True
        assert st.write_pair(_record(k, (1, 2, 3))) is False  # stored once
        with pytest.raises(sqlite3.IntegrityError):  # two grasps of one rank
            st.write_pair(_record(PairKey("p2", "g1", "s1"), (1, 1)))
        assert st.count() == 1
        assert len(st.grasps(st.pairs()[0]["id"])) == 2
        assert st.finished("s1") == {("p1", "g1")} and st.finished("other") == set()
        assert st.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_store_schema_is_documented():
    doc = (REPO / "docs" / "batch.md").read_text()
    db = sqlite3.connect(":memory:")
    from isfgrasp.store import _SCHEMA

    db.executescript(_SCHEMA)
    for (table,) in db.execute("SELECT name FROM sqlite_master WHERE type='table'"):
        assert f"`{table}`" in doc
        for col in db.execute(f"PRAGMA table_info({table})"):
            assert f"`{col[1]}`" in doc, (table, col[1])


# --------------------------------------------------------------------------- crash safety


def _cli(args: list[str]) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=f"{REPO / 'src'}{os.pathsep}"
               + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-m", "isfgrasp.cli", "batch", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)


def _snapshot(store: Path) -> dict:
    """Every pair with its grasps, keyed by the unique key; also the raw row count."""
    db = sqlite3.connect(f"file:{store}?mode=ro", uri=True)
    pairs = db.execute("SELECT id, part_digest, gripper_digest, settings_digest, status, "
                       "executable, best_fit_error_mm FROM pairs").fetchall()
    out = {}
    for pid, *key, status, ex, err in pairs:
        grasps = db.execute("SELECT rank, pose_json, joints_json FROM grasps WHERE pair_id=? "
                            "ORDER BY rank", (pid,)).fetchall()
        out[tuple(key)] = (status, ex, err, grasps)
    n = db.execute("SELECT COUNT(*) FROM pairs").fetchone()[0]
    db.close()
    return {"pairs": out, "rows": n}


def test_sigkill_mid_run_then_resume_gives_the_uninterrupted_rows(client, tmp_path):
    parts = [_cylinder(tmp_path / f"c{r}.stl", r * 1e-3) for r in (7, 8, 9, 10, 11)]
    args = [*map(str, parts), "--gripper", "groove-r10", "flat", "--samples", "8",
            "--workers", "1", "--no-progress"]
    reference = tmp_path / "reference.sqlite"
    run_batch(parts, ["groove-r10", "flat"], reference, SETTINGS, client=client)
    ref = _snapshot(reference)
    assert ref["rows"] == 10

    store = tmp_path / "killed.sqlite"
    proc = _cli([*args, "--store", str(store)])
    deadline = time.monotonic() + 600
    done = 0
    while time.monotonic() < deadline and proc.poll() is None:
        if store.exists():
            try:
                done = _snapshot(store)["rows"]
            except sqlite3.OperationalError:  # schema not created yet
                done = 0
            if done >= 1:
                break
        time.sleep(0.02)
    assert proc.poll() is None, proc.stdout.read().decode() if proc.stdout else ""
    os.killpg(proc.pid, signal.SIGKILL)  # the client and its cluster, as with kill -9
    proc.wait()
    killed = _snapshot(store)
    assert 1 <= killed["rows"] < 10, killed["rows"]

    resumed = _cli([*args, "--store", str(store)])
    out, _ = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, out.decode()
    assert f"{killed['rows']} already in" in out.decode()
    final = _snapshot(store)
    assert final["rows"] == len(final["pairs"]) == 10  # 0 duplicated
    assert final["pairs"].keys() == ref["pairs"].keys()  # 0 lost
    for key, (status, ex, err, grasps) in ref["pairs"].items():
        s2, ex2, err2, grasps2 = final["pairs"][key]
        assert (s2, ex2) == (status, ex)
        assert err2 == pytest.approx(err, rel=1e-9)
        assert grasps2 == grasps


# --------------------------------------------------------------------------- CLI


def test_cli_bad_input_exits_2_with_one_line(tmp_path, capsys):
    assert main(["batch", str(tmp_path / "a.stl"), "--gripper", "no-such-gripper",
                 "--store", str(tmp_path / "s.sqlite"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--gripper" in err[0]
    assert main(["design", str(tmp_path / "a.stl"), "--family", "groove",
                 "--param", "radius=9"]) == 2
    assert "NAME=LO:HI" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "none.sqlite")]) == 2
    assert "no such results store" in capsys.readouterr().err
    assert not (tmp_path / "report.html").exists()


# --------------------------------------------------------------------------- report


def test_report_opens_in_headless_chromium_and_shows_its_plots(batch_store, tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("chromium is not installed")
    from isfgrasp.family_report import write_report

    html = write_report(batch_store, tmp_path / "report.html", png=tmp_path / "report.png")
    flags = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
             f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run([*flags, "--dump-dom", html.as_uri()], capture_output=True,
                         timeout=120, text=True).stdout
    assert dom.count('<img alt="') == 4  # executable, coverage, hold force, disagreement
    assert dom.count('src="data:image/png;base64,') == 4
    shot = tmp_path / "shot.png"
    subprocess.run([*flags, "--window-size=1200,3200", f"--screenshot={shot}", html.as_uri()],
                   capture_output=True, timeout=120, check=True)
    img = _png_pixels(shot)
    # the page itself is black on white; the bars of the two grippers are matplotlib's
    # tab:blue (31, 119, 180) and tab:orange (255, 127, 14): seen only if the plots render
    for colour in ((31, 119, 180), (255, 127, 14)):
        hits = np.all(np.abs(img[..., :3].astype(int) - colour) <= 3, axis=-1).sum()
        assert hits > 2000, (colour, hits)
    assert (tmp_path / "report.png").stat().st_size > 10_000


def _png_pixels(path: Path) -> np.ndarray:
    import matplotlib.image

    a = matplotlib.image.imread(path)
    return (a * 255).round().astype(np.uint8) if a.dtype != np.uint8 else a


# --------------------------------------------------------------------------- design


def _gap_model(r: float, R: float, depth: float = 4.0) -> float:
    """Mean gap (mm) between a groove arc of radius r and a cylinder of radius R seated in it
    (the closed-form geometry the hand-worked best comes from, see the design test)."""
    tm = np.arccos((r - depth) / r)  # half angle of the groove arc
    t = np.linspace(-tm, tm, 2001)
    p = np.stack([r * np.sin(t), -r * np.cos(t)], axis=1)  # arc, groove centre at origin
    # r >= R: the cylinder rests on the groove's bottom; r < R: on its two rims
    c = -(r - R) if r >= R else -r * np.cos(tm) + np.sqrt(R**2 - (r * np.sin(tm)) ** 2)
    return float(np.abs(np.linalg.norm(p - [0.0, c], axis=1) - R).mean())


def test_design_picks_the_hand_worked_groove_radius(client, tmp_path):
    """Cylinders of radius 8, 9 and 10 mm; grooves 4 mm deep of radius 7..12 mm.

    Hand-worked best: a cylinder of radius R in a groove of radius r >= R sits on the
    groove's bottom and the gap at arc angle t is |(r - R) e_y + r (sin t, -cos t)| - R,
    about (r - R)(1 - cos t): about 0.16 mm of mean gap per mm of excess radius. In a groove
    smaller than itself it sits on the two rims and the gap is largest at the bottom: about
    0.35 mm per mm. The design score is the mean of 1 - fit error / 2 mm, so the best radius
    minimises the summed mean gap over the family, sum_R gap(r, R). Its slope between 9 and
    10 mm is 2 x 0.16 - 0.35 < 0 and above 10 mm 3 x 0.16 > 0: the best is r = 10 mm, the
    family's largest radius (the closed form below, evaluated on a fine grid, gives 10.0).
    """
    rs = np.linspace(7.0, 12.0, 501)
    total = [sum(_gap_model(r, R) for R in (8.0, 9.0, 10.0)) for r in rs]
    best_by_hand = float(rs[int(np.argmin(total))])
    assert best_by_hand == pytest.approx(10.0, abs=0.05)

    from isfgrasp.design import parse_param, run_design

    parts = [_cylinder(tmp_path / f"cyl{R}.stl", R * 1e-3) for R in (8, 9, 10)]
    res = run_design(parts, "groove", [parse_param("radius=7:12:1", "groove")],
                     tmp_path / "best", settings=BatchSettings(samples=20), client=client)
    assert res.method == "grid" and len(res.candidates) == 6
    picked = res.best["values"]["radius"]
    assert abs(picked - best_by_hand) <= 1.0, res.candidates
    out = tmp_path / "best"
    from isfgrasp.gripper import load_gripper

    g = load_gripper(next((out / "gripper").glob("*.gripper.toml")))
    assert len(g.fingers) == 2
    for stl in (out / "print").glob("*.stl"):
        m = trimesh.load(stl)
        assert m.is_watertight and 30 < m.extents.max() < 60  # millimetres
    assert len(list((out / "print").glob("*.stl"))) == 2
    doc = json.loads((out / "design.json").read_text())
    assert doc["best"]["values"]["radius"] == picked and len(doc["candidates"]) == 6
    assert (out / "score.png").stat().st_size > 5000


def test_part_digest_cache_rehashes_changed_files(tmp_path):
    p = tmp_path / "a.stl"
    p.write_bytes(b"x" * 100)
    calls = []

    def digest(path: Path) -> str:
        calls.append(path)
        return part_digest(path)

    with Store(tmp_path / "s.sqlite") as st:
        first = st.part_digests([p], digest)
        assert st.part_digests([p], digest) == first and len(calls) == 1  # cached
        p.write_bytes(b"y" * 100)  # same size, new content and modification time
        os.utime(p, ns=(p.stat().st_atime_ns, p.stat().st_mtime_ns + 1_000_000))
        assert st.part_digests([p], digest) == [part_digest(p)] != first
        assert len(calls) == 2


def test_design_uses_optuna_when_the_grid_exceeds_the_budget(client, tmp_path):
    from isfgrasp.design import parse_param, run_design

    parts = [_cylinder(tmp_path / "cyl9.stl", 0.009)]
    res = run_design(parts, "groove", [parse_param("radius=7:12:1", "groove")],
                     tmp_path / "best", budget=2, settings=BatchSettings(samples=8),
                     client=client)
    assert res.method == "optuna-tpe" and len(res.candidates) == 2
    for c in res.candidates:
        assert c["values"]["radius"] in {7.0, 8.0, 9.0, 10.0, 11.0, 12.0}
        assert c["feasible"] and 0.0 <= c["score"] <= 1.0
    assert res.best["score"] == max(c["score"] for c in res.candidates)
    assert (tmp_path / "best" / "design.json").is_file()


def test_design_parameters_and_score():
    from isfgrasp.design import build_params, design_score, parse_param
    from isfgrasp.errors import InputError

    r = parse_param("radius=6:14:2", "groove")
    assert r.grid() == [6.0, 8.0, 10.0, 12.0, 14.0]
    assert parse_param("angle=60:120", "vgroove").step is None
    for bad in ("radius=9", "radius=9:8", "angle=60:90", "radius=a:b", "radius=1:2:0"):
        with pytest.raises(InputError):
            parse_param(bad, "groove")
    p = build_params("groove", {"radius": 9.0})
    assert p.pad.radius == pytest.approx(0.009) and p.pad.depth == pytest.approx(0.004)
    assert build_params("groove", {"radius": 9.0}).name == p.name != build_params(
        "groove", {"radius": 9.5}).name
    with pytest.raises(InputError):
        build_params("groove", {"radius": 3.0})  # deeper than its radius
    row = {"status": "ok", "executable": 2, "best_fit_error_mm": 0.5, "sim_top1_success": 0}
    assert design_score(row, simulate=False) == pytest.approx(0.75)
    assert design_score(row, simulate=True) == 0.0
    assert design_score({**row, "best_fit_error_mm": 3.0}, simulate=False) == 0.0
    assert design_score({**row, "executable": 0}, simulate=False) == 0.0


def test_local_cluster_keeps_dask_info_lines_off_the_users_terminal(caplog):
    # `isfgrasp batch` printed some twenty INFO lines of distributed's scheduler and nanny
    # (scheduler address, workers registered, closing) at the default verbosity; only
    # warnings of other libraries belong there (-v is for isfgrasp's own progress)
    import logging

    from isfgrasp.batch import local_cluster

    with caplog.at_level(logging.INFO):
        cluster = local_cluster(1)
        cluster.close()
    noise = [r for r in caplog.records
             if r.name.startswith("distributed") and r.levelno < logging.WARNING]
    assert not noise, [f"{r.name}: {r.getMessage()}" for r in noise[:5]]
