"""Benchmark: batch throughput on Dask with 1 and 2 workers, the per-pair cost split, the
store's share of the run and the resume overhead for 1,000 finished pairs.

The parts are the first ``--parts`` shared objects (``objects.json``), scaled to metres and
written as STL, with the built-in grippers ``groove-r10`` and ``flat``. The 1- and 2-worker
runs alternate (``--rounds`` of each, in the order 1-2, 2-1, 1-2, ...) in this one process,
each on a fresh store and a LocalCluster started before timing (so the figures are the
steady rate, cluster start-up is reported apart); the machine's load is recorded before
and after every run. A small ``--simulate`` run gives the simulation's per-pair cost. The
resume figure: a store holding 1,000 finished pairs (real planner records of one part,
written under the keys of 1,000 distinct part files), then ``run_batch`` over those 1,000
parts, which must skip them all. Writes ``benchmarks/results/batch.md`` and ``batch.json``.

Usage: ``python benchmarks/bench_batch.py [--shared ../shared] [--parts 6] [--rounds 2]
[--samples 60] [--sim-parts 2]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from isfgrasp.batch import (
    BatchSettings,
    local_cluster,
    make_tasks,
    part_digest,
    run_batch,
    run_pair,
)
from isfgrasp.objects import load_object
from isfgrasp.store import Store

HERE = Path(__file__).resolve().parent
GRIPPERS = ["groove-r10", "flat"]


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def scaled_parts(shared: Path, out: Path) -> list[Path]:
    spec = json.loads((shared / "objects" / "objects.json").read_text())
    parts = []
    for o in spec["objects"]:
        obj = load_object(shared / "objects" / o["file"], scale=o["scale"])
        p = out / f"{o['name']}.stl"
        obj.mesh.export(p)
        parts.append(p)
    return parts


def timed_run(parts: list[Path], workers: int, settings: BatchSettings, store: Path
              ) -> dict:
    from distributed import Client

    t0 = time.perf_counter()
    cluster = local_cluster(workers)
    client = Client(cluster)
    client.wait_for_workers(workers)
    startup = time.perf_counter() - t0
    load_before = load()
    try:
        res = run_batch(parts, GRIPPERS, store, settings, client=client)
    finally:
        client.close()
        cluster.close()
    with Store(store, readonly=True) as st:
        rows = st.pairs()
    n = res.ok + res.failed

    def mean(col: str) -> float:
        return float(np.mean([r[col] or 0.0 for r in rows]))

    cpu = float(sum(r["cpu_s"] or 0.0 for r in rows))
    return {"workers": workers, "pairs": n, "failed": res.failed, "wall_s": res.wall_s,
            "worker_cpu_s": cpu, "cores_used": cpu / res.wall_s, "cpu_per_pair_s": cpu / n,
            "pairs_per_min": 60.0 * n / res.wall_s, "cluster_startup_s": startup,
            "store_write_s": res.write_s, "store_write_share": res.write_s / res.wall_s,
            "per_pair_s": {"gripper": mean("gripper_s"), "prepare": mean("prepare_s"),
                           "plan": mean("plan_s"), "simulate": mean("simulate_s")},
            "load_before": load_before, "load_after": load()}


def _noop(i: int) -> int:
    return i


def scheduler_overhead(n: int = 2000) -> dict:
    """Round trip of ``n`` trivial tasks through a 2-worker LocalCluster: the scheduler's
    and the client's serial cost per task."""
    from distributed import Client, wait

    cluster = local_cluster(2)
    client = Client(cluster)
    try:
        client.wait_for_workers(2)
        wait(client.map(_noop, range(100), pure=False))  # warm-up
        t0 = time.perf_counter()
        wait(client.map(_noop, range(n), pure=False))
        dt = time.perf_counter() - t0
    finally:
        client.close()
        cluster.close()
    return {"tasks": n, "seconds": dt, "per_task_s": dt / n, "load": load()}


def resume_overhead(part: Path, tmp: Path, settings: BatchSettings, n: int = 1000) -> dict:
    """Time a resumed run over ``n`` finished pairs (nothing left to plan)."""
    task = make_tasks([part], ["groove-r10"], settings)[0]
    rec = run_pair(task)  # one real record (its grasps), reused under n keys
    assert rec.status == "ok", rec.error
    data = part.read_bytes()
    parts = []
    for i in range(n):  # distinct files: a binary STL's 80-byte header differs
        p = tmp / f"part{i:04d}.stl"
        header = f"copy {i}".encode().ljust(80, b" ")
        p.write_bytes(header + data[80:])
        parts.append(p)
    store = tmp / "resume.sqlite"
    t0, c0 = time.perf_counter(), time.process_time()
    with Store(store) as st:
        # as the batch that finished them did: digests computed (and cached) once
        tasks = make_tasks(parts, ["groove-r10"], settings, st.part_digests(parts, part_digest))
        st.add_settings(settings.digest(), settings.as_dict())
        for t in tasks:
            st.write_pair(dataclasses.replace(rec, key=t.key, part_path=t.part_path))
        write_s = st.write_s
    fill_s, fill_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    times, cpu = [], []
    for _ in range(3):
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_batch(parts, ["groove-r10"], store, settings)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        assert res.submitted == 0 and res.skipped == n
    t0 = time.perf_counter()
    make_tasks(parts, ["groove-r10"], settings)
    digest_s = time.perf_counter() - t0  # hashing every file (no digest cache)
    with Store(store, readonly=True) as st:
        t0 = time.perf_counter()
        st.finished(settings.digest())
        query_s = time.perf_counter() - t0
        grasps = st.db.execute("SELECT COUNT(*) FROM grasps").fetchone()[0]
    return {"finished_pairs": n, "grasps_stored": grasps, "resume_s": statistics.median(times),
            "resume_runs_s": times, "resume_cpu_s": statistics.median(cpu), "load": load(),
            "digests_s": digest_s, "query_s": query_s,
            "write_per_pair_s": write_s / n, "fill_s": fill_s, "fill_cpu_s": fill_cpu_s,
            "part_bytes": len(data)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=HERE.parent.parent / "shared")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--samples", type=int, default=60)
    ap.add_argument("--parts", type=int, default=6, help="shared objects used (default 6)")
    ap.add_argument("--sim-parts", type=int, default=2)
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--from-json", type=Path, help="only re-render batch.md from this json")
    ap.add_argument("--finish", type=Path, help="take the runs of this batch.partial.json "
                    "(an interrupted run) and measure only resume and scheduler overheads")
    args = ap.parse_args(argv)
    if args.from_json:
        doc = json.loads(args.from_json.read_text())
        doc["summary"] = summarize(doc)
        (args.out / "batch.json").write_text(json.dumps(doc, indent=1) + "\n")
        (args.out / "batch.md").write_text(markdown(doc) + "\n")
        print(markdown(doc))
        return 0
    settings = BatchSettings(samples=args.samples, seed=0)
    tmp = Path(tempfile.mkdtemp(prefix="bench-batch-"))
    parts = scaled_parts(args.shared, tmp)[:args.parts]
    runs: list[dict] = []
    if args.finish:
        raw = json.loads(args.finish.read_text())
        runs, sim = raw["runs"], raw.get("simulate_run")
        resume = raw.get("resume") or resume_overhead(parts[0], tmp, settings)
        print(json.dumps(resume))
        sched = raw.get("scheduler") or scheduler_overhead()
        print(json.dumps(sched))
        return _write(args.out, parts, settings, runs, sim, resume, sched, interrupted=True)
    partial = args.out / "batch.partial.json"
    args.out.mkdir(parents=True, exist_ok=True)

    def keep(**raw: object) -> None:  # what is measured so far survives an interrupted run
        partial.write_text(json.dumps({"runs": runs, **raw}, indent=1) + "\n")

    # warm-up: numba caches and the grippers' link grids on disk (not timed)
    run_batch(parts[:1], GRIPPERS, tmp / "warm.sqlite", BatchSettings(samples=2), workers=1)
    for r in range(args.rounds):
        # 1 then 2 workers, then 2 then 1: a drift of the machine's speed over the run
        # (seen: 12 % slower CPU per pair from the first run to the last) favours neither
        for w in ((1, 2) if r % 2 == 0 else (2, 1)):
            res = timed_run(parts, w, settings, tmp / f"run{r}-{w}.sqlite")
            runs.append(res)
            keep()
            print(json.dumps(res))
    sim = None
    if args.sim_parts:
        sim_settings = BatchSettings(samples=args.samples, seed=0, simulate=True, sim_top=1)
        sim = timed_run(parts[:args.sim_parts], 2, sim_settings, tmp / "sim.sqlite")
        keep(simulate_run=sim)
        print(json.dumps(sim))
    resume = resume_overhead(parts[0], tmp, settings)
    keep(simulate_run=sim, resume=resume)
    print(json.dumps(resume))
    sched = scheduler_overhead()
    print(json.dumps(sched))

    partial.unlink(missing_ok=True)
    return _write(args.out, parts, settings, runs, sim, resume, sched)


def _write(out: Path, parts: list[Path], settings: BatchSettings, runs: list[dict],
           sim: dict | None, resume: dict, sched: dict, interrupted: bool = False) -> int:
    doc = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                       "platform": platform.platform()},
           "parts": len(parts), "grippers": GRIPPERS, "settings": settings.as_dict(),
           "nice": os.nice(0), "runs": runs, "simulate_run": sim, "resume": resume,
           "scheduler": sched, "finished_from_partial": interrupted}
    doc["summary"] = summarize(doc)
    out.mkdir(parents=True, exist_ok=True)
    (out / "batch.json").write_text(json.dumps(doc, indent=1) + "\n")
    (out / "batch.md").write_text(markdown(doc) + "\n")
    print(markdown(doc))
    return 0


def summarize(doc: dict) -> dict:
    """The figures, from the raw measurements of ``doc``."""
    runs, sim, resume, sched = doc["runs"], doc["simulate_run"], doc["resume"], doc["scheduler"]

    def agg(w: int) -> dict:
        rs = [x for x in runs if x["workers"] == w]
        return {"pairs_per_min": statistics.mean(x["pairs_per_min"] for x in rs),
                "cpu_per_pair_s": statistics.mean(x["cpu_per_pair_s"] for x in rs),
                "cores_used": statistics.mean(x["cores_used"] for x in rs),
                "per_pair_s": {k: statistics.mean(x["per_pair_s"][k] for x in rs)
                               for k in rs[0]["per_pair_s"]}}

    one, two = agg(1), agg(2)
    # a dedicated core spends a pair's CPU seconds in wall time (one thread per worker)
    worker_s = one["cpu_per_pair_s"]
    sim_s = sim["cpu_per_pair_s"] if sim else None
    serial = resume["write_per_pair_s"] + (sched.get("per_task_s") or 0.0)
    per_hour = 100 * 3600 / worker_s
    return {"pairs_per_min_1": one["pairs_per_min"], "pairs_per_min_2": two["pairs_per_min"],
            "speedup_2_over_1": two["pairs_per_min"] / one["pairs_per_min"],
            "cores_used_1": one["cores_used"], "cores_used_2": two["cores_used"],
            "cpu_per_pair_s_1": one["cpu_per_pair_s"], "cpu_per_pair_s_2": two["cpu_per_pair_s"],
            "cpu_efficiency_2_over_1": one["cpu_per_pair_s"] / two["cpu_per_pair_s"],
            "max_store_write_share": max(x["store_write_share"] for x in runs),
            "resume_s_1000": resume["resume_s"], "per_pair_s_1_worker": one["per_pair_s"],
            "simulate_cpu_per_pair_s": sim_s,
            "cluster_100_pairs_per_hour_plan": per_hour,
            "cluster_100_pairs_per_hour_sim": None if sim_s is None else 100 * 3600 / sim_s,
            "serial_per_pair_s": serial, "serial_limit_pairs_per_hour": 3600 / serial,
            "client_busy_at_100_workers": per_hour * serial / 3600}


def markdown(doc: dict) -> str:
    s = doc["summary"]
    c = s["per_pair_s_1_worker"]
    r = doc["resume"]
    lines = [
        "# Batch throughput (bench_batch.py)",
        "",
        f"{doc['parts']} shared objects (the first of objects.json) x "
        f"{len(doc['grippers'])} grippers "
        f"({', '.join(doc['grippers'])}) = {doc['runs'][0]['pairs']} pairs per run, "
        f"{doc['settings']['samples']} samples, seed 0; {doc['machine']['cpus']}-core machine "
        f"(its load: the table's last two columns), benchmark at nice {doc.get('nice', 0)} "
        "(load average 1/5/15 min "
        "before and after each run below). "
        "1- and 2-worker runs alternate (1-2, 2-1, ...) in one process; each on a fresh "
        "store, the cluster "
        "started before timing.",
        "",
        "| run | workers | pairs/min | wall s | cores the workers got | worker CPU s per pair "
        "| store writes | cluster start s | load before | load after |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, x in enumerate(doc["runs"]):
        lines.append(f"| {i + 1} | {x['workers']} | {x['pairs_per_min']:.2f} | "
                     f"{x['wall_s']:.1f} | {x['cores_used']:.2f} | {x['cpu_per_pair_s']:.2f} | "
                     f"{100 * x['store_write_share']:.2f} % | "
                     f"{x['cluster_startup_s']:.1f} | {x['load_before']} | {x['load_after']} |")
    lines += [
        "",
        f"- 2 workers / 1 worker: **{s['speedup_2_over_1']:.2f}x** "
        f"({s['pairs_per_min_2']:.2f} vs {s['pairs_per_min_1']:.2f} pairs/min; target >= 1.8x). "
        f"The workers got {s['cores_used_2']:.2f} cores with 2 workers and "
        f"{s['cores_used_1']:.2f} with 1 on this shared machine; CPU seconds per pair "
        f"{s['cpu_per_pair_s_2']:.2f} (2 workers) vs {s['cpu_per_pair_s_1']:.2f} (1): "
        f"per-CPU efficiency {s['cpu_efficiency_2_over_1']:.2f}, i.e. on two free cores "
        f"about {2 * s['cpu_efficiency_2_over_1']:.2f}x.",
        f"- Per pair (1-worker runs, mean wall seconds; the load is in the table above): "
        "gripper load "
        f"{c['gripper']:.3f} s (once per worker and gripper, then cached), prepare "
        f"{c['prepare']:.3f} s, plan {c['plan']:.3f} s; worker CPU per pair "
        f"{s['cpu_per_pair_s_1']:.2f} s"
        + (f"; with simulation (top grasp, lift-and-shake with force-margin bisection, "
           f"{doc['simulate_run']['pairs']} pairs, 2 workers) simulate "
           f"{doc['simulate_run']['per_pair_s']['simulate']:.1f} s wall, "
           f"{s['simulate_cpu_per_pair_s']:.1f} s CPU per pair in all"
           if s["simulate_cpu_per_pair_s"] is not None else
           "; the simulation run was not measured (run interrupted, finished with --finish)"
           if doc.get("finished_from_partial") else "") + ".",
        f"- Store writes: at most {100 * s['max_store_write_share']:.2f} % of a run "
        f"(target <= 5 %); {1e3 * r['write_per_pair_s']:.2f} ms per pair with "
        f"{r['grasps_stored'] // r['finished_pairs']} grasps.",
        f"- Resume over {r['finished_pairs']} finished pairs: **{r['resume_s']:.3f} s** wall, "
        f"{r['resume_cpu_s']:.3f} s CPU (load {r['load']}) "
        f"(target < 1 s; part digests from the store's cache of size and mtime; hashing "
        f"all {r['finished_pairs']} files of {r['part_bytes'] / 1e3:.0f} kB again: "
        f"{r['digests_s']:.3f} s), "
        f"store query {1e3 * r['query_s']:.1f} ms; no cluster is started.",
        f"- A 100-worker cluster (one core each) at these CPU costs per pair: "
        f"{s['cluster_100_pairs_per_hour_plan']:.0f} pairs/h planning"
        + (f", {s['cluster_100_pairs_per_hour_sim']:.0f} pairs/h with simulation"
           if s["cluster_100_pairs_per_hour_sim"] else "")
        + f". Serial per pair: the client's store write {1e3 * r['write_per_pair_s']:.2f} ms "
        + (f"and the scheduler's round trip {1e3 * doc['scheduler']['per_task_s']:.2f} ms "
           f"({doc['scheduler']['tasks']} no-op tasks, load {doc['scheduler']['load']})"
           if doc["scheduler"].get("per_task_s") else
           "(the scheduler's round trip was not measured: run interrupted)")
        + ", a cap of "
        + f"{s['serial_limit_pairs_per_hour']:.0f} pairs/h; at 100 workers the client is busy "
        f"{100 * s['client_busy_at_100_workers']:.1f} % of the time.",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
