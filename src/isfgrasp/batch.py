"""Batch planning of many (part, gripper) pairs on Dask, into a crash-safe store.

Each pair is one Dask task (:func:`run_pair`) that loads the part, prepares the scene, plans
and, if asked, simulates the top grasps; it returns a :class:`~isfgrasp.store.PairRecord`.
A worker loads each gripper once and keeps it in a per-process cache keyed by the gripper
package's digest. The client (:func:`run_batch`) writes every finished pair to the SQLite
store in one transaction as it arrives; nothing else writes. A pair is identified by the
digests of the part file, the gripper package and the settings, so a run that was killed
at any moment and is started again skips the pairs already stored (see
:mod:`isfgrasp.store`). A part that cannot be read or planned becomes a failed pair with
its error message; the batch goes on.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import re
import sys
import time
import tomllib
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import __version__
from .errors import GripperFormatError, InputError, IsfgraspError, MissingExtraError
from .store import GraspRow, PairKey, PairRecord, Store

if TYPE_CHECKING:
    from .gripper import Gripper

__all__ = ["BatchSettings", "PairTask", "BatchResult", "run_pair", "run_batch", "part_digest",
           "gripper_digest", "make_tasks", "local_cluster"]

log = logging.getLogger(__name__)

#: Environment of LocalCluster workers: one thread each, so N workers use N cores.
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                     "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}


@dataclass(frozen=True)
class BatchSettings:
    """Planning (and simulation) settings shared by every pair of a batch; their digest is
    part of each pair's key."""

    samples: int = 60
    seed: int = 0
    clusters: int = 6
    scale: float | None = None
    units: str | None = None
    grip_force: float = 10.0
    simulate: bool = False
    sim_top: int = 1
    sim_margin: bool = True

    def __post_init__(self) -> None:
        if self.samples < 1 or self.clusters < 1 or self.sim_top < 1:
            raise InputError(f"samples, clusters and sim_top must be >= 1, got {self!r}",
                             field="--samples", fix="use positive counts")
        if self.scale is not None and self.units is not None:
            raise InputError("give either a scale or units, not both", field="--scale",
                             fix="drop one of --scale / --units")

    def as_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "isfgrasp": __version__}

    def digest(self) -> str:
        text = json.dumps(self.as_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:32]


@dataclass(frozen=True)
class PairTask:
    """What a worker needs for one pair (paths must be readable on the workers)."""

    key: PairKey
    part_path: str
    gripper_spec: str  # a *.gripper.toml path or a built-in name
    settings: BatchSettings


@dataclass(frozen=True)
class BatchResult:
    submitted: int
    skipped: int
    ok: int
    failed: int
    wall_s: float
    write_s: float
    records: tuple[PairRecord, ...] = ()  # with keep_records: every pair written
    failures: tuple[PairRecord, ...] = ()  # the failed pairs written by this run


# ---------------------------------------------------------------------------- digests


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def part_digest(path: str | Path) -> str:
    """SHA-256 of the part file's bytes; a file that cannot be read gets a digest of its
    absolute path (the task then fails with the reason and is recorded as failed)."""
    p = Path(path)
    try:
        return _sha(p.read_bytes())[:32]
    except OSError:
        return "unreadable-" + _sha(str(p.resolve()).encode())[:21]


_URDF_FILES = re.compile(r'filename\s*=\s*"([^"]+)"')


def _resolve_mesh(ref: str, urdf_dir: Path) -> Path | None:
    if ref.startswith("package://"):
        rest = ref[len("package://"):].split("/", 1)[-1]
        for base in (urdf_dir, *urdf_dir.parents):
            if (base / rest).is_file():
                return base / rest
        return None
    if ref.startswith("file://"):
        ref = ref[len("file://"):]
    p = urdf_dir / ref
    return p if p.is_file() else None


def gripper_digest(spec: str) -> tuple[str, str]:
    """``(digest, toml path)`` of a gripper given as a ``*.gripper.toml`` path or a built-in
    name: SHA-256 over the TOML, the URDF it names, the URDF's meshes and the contact meshes
    (a reference that cannot be resolved enters the digest as its text)."""
    from .cli import resolve_gripper_path

    toml_path = resolve_gripper_path(spec)
    h = hashlib.sha256()
    try:
        raw = toml_path.read_bytes()
    except OSError as e:
        raise GripperFormatError(f"cannot read the gripper file ({e.strerror})", path=toml_path,
                                 field="--gripper", fix="give an existing *.gripper.toml or a "
                                 "built-in name") from None
    h.update(raw)
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError):
        return h.hexdigest()[:32], str(toml_path)  # load_gripper reports it on the worker
    files: list[Path] = []
    refs: list[str] = []
    urdf = doc.get("urdf")
    if isinstance(urdf, str) and (toml_path.parent / urdf).is_file():
        urdf_path = toml_path.parent / urdf
        files.append(urdf_path)
        for ref in _URDF_FILES.findall(urdf_path.read_text("utf-8", errors="replace")):
            found = _resolve_mesh(ref, urdf_path.parent)
            files.append(found) if found is not None else refs.append(ref)
    for finger in doc.get("fingers") or []:
        mesh = finger.get("contact_mesh") if isinstance(finger, dict) else None
        if isinstance(mesh, str) and (toml_path.parent / mesh).is_file():
            files.append(toml_path.parent / mesh)
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    for r in refs:
        h.update(r.encode())
    return h.hexdigest()[:32], str(toml_path)


def make_tasks(parts: Sequence[str | Path], grippers: Sequence[str | tuple[str, str]],
               settings: BatchSettings, part_digests: Sequence[str] | None = None
               ) -> list[PairTask]:
    """One task per (part, gripper), grippers outermost; duplicates (same digests) once.
    A gripper is a spec or an already computed ``(digest, toml path)``."""
    sd = settings.digest()
    digests = part_digests if part_digests is not None else [part_digest(p) for p in parts]
    part_keys = [(str(Path(p)), d) for p, d in zip(parts, digests, strict=True)]
    tasks: list[PairTask] = []
    seen: set[PairKey] = set()
    for spec in grippers:
        gd, toml_path = spec if isinstance(spec, tuple) else gripper_digest(spec)
        for path, pd in part_keys:
            key = PairKey(pd, gd, sd)
            if key not in seen:
                seen.add(key)
                tasks.append(PairTask(key, path, toml_path, settings))
    return tasks


# ---------------------------------------------------------------------------- worker

_GRIPPERS: dict[str, Gripper] = {}  # per worker process: gripper digest -> loaded gripper


def _cached_gripper(task: PairTask) -> tuple[Gripper, bool]:
    """The task's gripper, loaded (with its collision grids) once per worker process."""
    g = _GRIPPERS.get(task.key.gripper_digest)
    if g is not None:
        return g, True
    from .collision import link_geometry
    from .gripper import load_gripper

    g = load_gripper(task.gripper_spec)
    link_geometry(g)  # collision grids, memoised on the gripper object
    _GRIPPERS[task.key.gripper_digest] = g
    return g, False


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


def run_pair(task: PairTask) -> PairRecord:
    """Plan (and simulate) one pair; never raises for a bad part: the record says
    ``status="failed"`` and the error."""
    part = Path(task.part_path)
    base: dict[str, Any] = {"key": task.key, "part_path": str(part), "part_name": part.name,
                            "gripper_spec": task.gripper_spec, "worker": _worker_name()}
    timing: dict[str, float] = {}
    summary: dict[str, Any] = {}
    gripper_name = Path(task.gripper_spec).name.removesuffix(".gripper.toml")
    cpu0 = time.process_time()
    try:
        t0 = time.perf_counter()
        gripper, cached = _cached_gripper(task)
        gripper_name = gripper.name
        summary["gripper_cached"] = cached
        timing["gripper_s"] = 0.0 if cached else time.perf_counter() - t0
        grasps = _plan_pair(task, gripper, timing, summary)
        timing["cpu_s"] = time.process_time() - cpu0
        return PairRecord(gripper=gripper_name, status="ok", summary=summary, timing=timing,
                          grasps=grasps, **base)
    except (IsfgraspError, OSError) as e:
        msg = f"{type(e).__name__}: {e}"
    except Exception as e:  # noqa: BLE001 - a pair's failure must not stop the batch
        last = traceback.format_exception(e)[-2].strip() if e.__traceback__ else ""
        msg = f"{type(e).__name__}: {e} ({last})"
    log.warning("pair %s x %s failed: %s", part.name, gripper_name, msg)
    return PairRecord(gripper=gripper_name, status="failed", error=msg, summary=summary,
                      timing=timing, **base)


def _plan_pair(task: PairTask, gripper: Gripper, timing: dict[str, float],
               summary: dict[str, Any]) -> tuple[GraspRow, ...]:
    """Plan (and simulate); fills ``timing`` and ``summary``, returns the grasp rows."""
    from .io import grasps_document
    from .objects import load_object
    from .planner import PlanConfig, Planner

    st = task.settings
    t0 = time.perf_counter()
    obj = load_object(task.part_path, scale=st.scale, units=st.units)  # type: ignore[arg-type]
    planner = Planner(gripper, PlanConfig(samples=st.samples, clusters=st.clusters,
                                          seed=st.seed, grip_force=st.grip_force))
    scene = planner.prepare(obj)
    t1 = time.perf_counter()
    result = planner.plan(scene)
    t2 = time.perf_counter()
    timing["prepare_s"], timing["plan_s"] = t1 - t0, t2 - t1
    doc = grasps_document(result, gripper, object_path=str(Path(task.part_path).resolve()),
                          scale=obj.scale)
    entries = doc["grasps"]
    sim: dict[int, Any] = {}
    summary.update(doc["summary"])
    if st.simulate and entries:
        from .sim import simulate_grasps

        if obj.mesh is None:
            raise InputError("--simulate needs a mesh, this part is a point cloud",
                             path=task.part_path, fix="give meshes or drop --simulate")
        report = simulate_grasps(doc, object_path=task.part_path, scale=obj.scale,
                                 gripper=gripper, top=st.sim_top, margin=st.sim_margin)
        sim = {r.rank: r for r in report.grasps}
        summary["sim_tested"] = len(sim)
        summary["sim_held"] = sum(r.success for r in sim.values())
        top = sim.get(1)
        summary["sim_top1_success"] = None if top is None else int(top.success)
        summary["sim_top1_margin_n"] = None if top is None else top.force_margin_n
    elif st.simulate:
        summary["sim_tested"] = summary["sim_held"] = 0
    timing["simulate_s"] = time.perf_counter() - t2 if st.simulate else 0.0
    rows = []
    for e in entries:
        cov = e["coverage"]
        r = sim.get(e["rank"])
        slip = None if r is None else r.lift.slip_mm
        rows.append(GraspRow(
            rank=e["rank"], executable=e["executable"], collision_free=e["collision_free"],
            fit_error_mm=e["fit_error_mm"], coverage_min=min(cov.values()),
            hold_force_n=e["hold_force_n"],
            # hands without a jaw width (not two fingers) store their aperture
            width_m=e["width"] if e.get("width") is not None else e["aperture"], pose=e["pose"],
            joints=e["joints"], coverage=cov,
            sim_success=None if r is None else bool(r.success),
            sim_margin_n=None if r is None else r.force_margin_n,
            sim_slip_mm=None if slip is None or slip != slip else float(slip)))
    ex = [g for g in rows if g.executable]
    forces = [g.hold_force_n for g in ex if g.hold_force_n is not None]
    summary["best_fit_error_mm"] = min((g.fit_error_mm for g in ex), default=None)
    summary["best_coverage"] = max((g.coverage_min for g in ex), default=None)
    summary["best_hold_force_n"] = min(forces, default=None)
    return tuple(rows)


# ---------------------------------------------------------------------------- client


def local_cluster(workers: int) -> Any:
    """A ``dask.distributed`` LocalCluster of ``workers`` single-threaded processes."""
    try:
        from distributed import LocalCluster
    except ImportError:
        raise MissingExtraError("batch", "distributed") from None
    # silence_logs turns down only distributed's own stream handlers; its loggers (level
    # INFO from dask's config) still pass scheduler and nanny chatter to the caller's
    # handlers, e.g. the command line's, which printed it at the default verbosity
    quiet = logging.getLogger("distributed")
    if quiet.getEffectiveLevel() < logging.WARNING:
        quiet.setLevel(logging.WARNING)
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                        dashboard_address=":0", silence_logs=logging.WARNING,
                        env=dict(SINGLE_THREAD_ENV))


Progress = Callable[[int, int, int, float], None]  # (done, total, failed, elapsed s)


def run_batch(parts: Sequence[str | Path], grippers: Sequence[str], store: str | Path | Store,
              settings: BatchSettings | None = None, *, scheduler: str | None = None,
              workers: int = 2, client: Any = None, progress: Progress | None = None,
              retry_failed: bool = False, keep_records: bool = False) -> BatchResult:
    """Plan every (part, gripper) pair not yet in ``store``.

    Parameters
    ----------
    parts, grippers : sequences
        Part files; gripper ``*.gripper.toml`` paths or built-in names.
    store : path or Store
        The SQLite results store (created if missing).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``); default: a LocalCluster
        of ``workers`` processes started for this run (not started when nothing is left).
    client : distributed.Client, optional
        Use this client (and its cluster) instead.
    retry_failed : bool
        Plan the pairs stored as failed again (their rows are replaced).
    """
    settings = settings or BatchSettings()
    if not parts or not grippers:
        raise InputError("no parts or no grippers given", field="PART / --gripper",
                         fix="give at least one part file and one gripper")
    t0 = time.perf_counter()
    gripper_keys = [gripper_digest(g) for g in grippers]  # bad input fails before the store
    st = store if isinstance(store, Store) else Store(store)
    own_store = not isinstance(store, Store)
    try:
        tasks = make_tasks(parts, gripper_keys, settings,
                           st.part_digests(parts, part_digest))
        sd = settings.digest()
        st.add_settings(sd, settings.as_dict())
        if retry_failed:
            st.forget_failed([t.key for t in tasks])
        done = st.finished(sd)
        todo = [t for t in tasks if (t.key.part_digest, t.key.gripper_digest) not in done]
        skipped = len(tasks) - len(todo)
        if skipped:
            log.info("resuming: %d of %d pairs already stored, %d to plan", skipped,
                     len(tasks), len(todo))
        ok = failed = 0
        records: list[PairRecord] = []
        failures: list[PairRecord] = []
        if todo:
            for rec in _execute(todo, scheduler=scheduler, workers=workers, client=client):
                if st.write_pair(rec):
                    ok += rec.status == "ok"
                    failed += rec.status == "failed"
                    if keep_records:
                        records.append(rec)
                    if rec.status == "failed":
                        failures.append(rec)
                if progress is not None:
                    progress(ok + failed, len(todo), failed, time.perf_counter() - t0)
        return BatchResult(len(todo), skipped, ok, failed, time.perf_counter() - t0,
                           st.write_s, tuple(records), tuple(failures))
    finally:
        if own_store:
            st.close()


def _execute(todo: list[PairTask], *, scheduler: str | None, workers: int, client: Any
             ) -> Any:
    """Yield each task's record as it finishes (a task whose worker died gets a failed
    record)."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise MissingExtraError("batch", "distributed") from None
    cluster = None
    own_client = client is None
    if client is None:
        if scheduler is None:
            if workers < 1:
                raise InputError(f"--workers must be >= 1, got {workers}", field="--workers",
                                 fix="e.g. --workers 2")
            cluster = local_cluster(workers)
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout=30)
            except OSError as e:
                raise InputError(f"cannot reach the Dask scheduler ({e})", field="--scheduler",
                                 fix="give the address of a running 'dask scheduler'") from None
    try:
        by_key = {}
        futures = []
        # the largest part files first (their pairs take longest): the last pairs to finish
        # are then short ones and no worker idles long at the end of a run
        sizes = {t.part_path: _file_size(t.part_path) for t in todo}
        for t in todo:
            k = "isfgrasp-pair-" + hashlib.sha256(
                json.dumps(dataclasses.asdict(t.key), sort_keys=True).encode()).hexdigest()[:24]
            f = client.submit(run_pair, t, key=k, pure=False, retries=1,
                              priority=sizes[t.part_path])
            by_key[f.key] = t
            futures.append(f)
        for f in as_completed(futures):
            t = by_key[f.key]
            if f.status == "finished":
                yield f.result()
            else:
                err = f.exception()
                name = Path(t.gripper_spec).name.removesuffix(".gripper.toml")
                yield PairRecord(key=t.key, part_path=t.part_path,
                                 part_name=Path(t.part_path).name, gripper=name,
                                 gripper_spec=t.gripper_spec, status="failed",
                                 error=f"{type(err).__name__}: {err}")
            f.release()
    finally:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()


def _file_size(path: str | Path) -> int:
    """Size of a part file in bytes (0 if it cannot be read: its pair fails on its worker
    with the file's own error)."""
    try:
        return os.stat(path).st_size
    except OSError:
        return 0


def progress_bar(total_hint: int | None = None) -> Any:
    """A tqdm bar on stderr showing pairs done, failures and pairs per minute."""
    from tqdm import tqdm

    bar = tqdm(total=total_hint, unit="pair", file=sys.stderr, dynamic_ncols=True)

    def update(done: int, total: int, failed: int, elapsed: float) -> None:
        bar.total = total
        bar.n = done
        bar.set_postfix_str(f"failed {failed}, {60 * done / max(elapsed, 1e-9):.1f} pairs/min",
                            refresh=False)
        bar.refresh()

    return bar, update
