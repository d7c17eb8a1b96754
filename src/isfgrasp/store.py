"""The batch results store: one SQLite file in WAL mode (schema in ``docs/batch.md``).

Only the batch client writes, one transaction per finished (part, gripper) pair: the pair's
row with its summary and timing, and one row per grasp. A pair is identified by the digests
of the part file, of the gripper package and of the planning settings; the ``UNIQUE``
constraint on that triple means a pair is stored at most once, and a run that was killed
(even mid-transaction: SQLite rolls an unfinished transaction back) resumes by skipping the
keys already present.
"""

from __future__ import annotations

import json
import os
import sqlite3
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import InputError

__all__ = ["SCHEMA_VERSION", "PairKey", "PairRecord", "GraspRow", "Store", "open_store"]

SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS settings (
    digest TEXT PRIMARY KEY,
    json   TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS pairs (
    id                 INTEGER PRIMARY KEY,
    part_digest        TEXT NOT NULL,
    gripper_digest     TEXT NOT NULL,
    settings_digest    TEXT NOT NULL REFERENCES settings(digest),
    part_path          TEXT NOT NULL,
    part_name          TEXT NOT NULL,
    gripper            TEXT NOT NULL,
    gripper_spec       TEXT NOT NULL,
    status             TEXT NOT NULL CHECK (status IN ('ok', 'failed')),
    error              TEXT,
    samples            INTEGER,
    collision_free     INTEGER,
    executable         INTEGER,
    object_mass_kg     REAL,
    best_fit_error_mm  REAL,
    best_coverage      REAL,
    best_hold_force_n  REAL,
    sim_tested         INTEGER,
    sim_held           INTEGER,
    sim_top1_success   INTEGER,
    sim_top1_margin_n  REAL,
    gripper_s          REAL,
    prepare_s          REAL,
    plan_s             REAL,
    simulate_s         REAL,
    cpu_s              REAL,
    worker             TEXT,
    finished_at        REAL NOT NULL,
    summary_json       TEXT,
    UNIQUE (part_digest, gripper_digest, settings_digest)
);
CREATE TABLE IF NOT EXISTS grasps (
    pair_id         INTEGER NOT NULL REFERENCES pairs(id) ON DELETE CASCADE,
    rank            INTEGER NOT NULL,
    executable      INTEGER NOT NULL,
    collision_free  INTEGER NOT NULL,
    fit_error_mm    REAL NOT NULL,
    coverage_min    REAL NOT NULL,
    hold_force_n    REAL,
    width_m         REAL NOT NULL,
    pose_json       TEXT NOT NULL,
    joints_json     TEXT NOT NULL,
    coverage_json   TEXT NOT NULL,
    sim_success     INTEGER,
    sim_margin_n    REAL,
    sim_slip_mm     REAL,
    PRIMARY KEY (pair_id, rank)
);
CREATE INDEX IF NOT EXISTS pairs_by_settings ON pairs (settings_digest);
CREATE TABLE IF NOT EXISTS part_files (
    path      TEXT PRIMARY KEY,
    size      INTEGER NOT NULL,
    mtime_ns  INTEGER NOT NULL,
    digest    TEXT NOT NULL
);
"""


@dataclass(frozen=True)
class PairKey:
    """The identity of one task: digests of the part file, the gripper package and the
    planning settings."""

    part_digest: str
    gripper_digest: str
    settings_digest: str


@dataclass(frozen=True)
class GraspRow:
    """One stored grasp (the fields of a grasps-file entry the report uses)."""

    rank: int
    executable: bool
    collision_free: bool
    fit_error_mm: float
    coverage_min: float
    hold_force_n: float | None
    width_m: float
    pose: list[list[float]]
    joints: dict[str, float]
    coverage: dict[str, float]
    sim_success: bool | None = None
    sim_margin_n: float | None = None
    sim_slip_mm: float | None = None


@dataclass(frozen=True)
class PairRecord:
    """A finished pair, as the worker returns it and the store writes it."""

    key: PairKey
    part_path: str
    part_name: str
    gripper: str
    gripper_spec: str
    status: str  # "ok" | "failed"
    error: str | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)
    grasps: tuple[GraspRow, ...] = ()
    worker: str | None = None


class Store:
    """A results store opened for reading and, by the batch client, writing."""

    def __init__(self, path: str | Path, *, readonly: bool = False) -> None:
        self.path = Path(path)
        self.write_s = 0.0  # seconds spent in write_pair (the client's serial share)
        try:
            if readonly:
                if not self.path.is_file():
                    raise InputError("no such results store", path=self.path,
                                     fix="give the --store file written by 'isfgrasp batch'")
                self.db = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True, timeout=30)
            else:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self.db = sqlite3.connect(self.path, timeout=30, isolation_level=None)
                self.db.execute("PRAGMA journal_mode=WAL")
                self.db.execute("PRAGMA synchronous=NORMAL")
                self.db.execute("PRAGMA foreign_keys=ON")
                self.db.executescript(_SCHEMA)
                self.db.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)",
                                (str(SCHEMA_VERSION),))
            row = self.db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
        except sqlite3.DatabaseError as e:
            raise InputError(f"not a results store ({e})", path=self.path,
                             fix="give a file written by 'isfgrasp batch --store'") from None
        if row is None or int(row[0]) != SCHEMA_VERSION:
            raise InputError(f"store schema version {None if row is None else row[0]}, "
                             f"expected {SCHEMA_VERSION}", path=self.path,
                             field="meta.schema_version",
                             fix="write a new store with this version of isfgrasp")

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ writing

    def add_settings(self, digest: str, settings: dict[str, Any]) -> None:
        self.db.execute("INSERT OR IGNORE INTO settings VALUES (?, ?)",
                        (digest, json.dumps(settings, sort_keys=True)))

    def part_digests(self, paths: Sequence[str | Path], compute: Callable[[Path], str]
                     ) -> list[str]:
        """Digest of each part file, reusing the stored one while the file's size and
        modification time are unchanged (as ``make`` and git do); new digests are stored
        in one transaction."""
        known = {p: (n, m, d) for p, n, m, d in
                 self.db.execute("SELECT path, size, mtime_ns, digest FROM part_files")}
        out: list[str] = []
        new = []
        for p in paths:
            path = Path(p)
            try:
                st = path.stat()
            except OSError:
                out.append(compute(path))
                continue
            key = os.path.abspath(path)
            hit = known.get(key)
            if hit is not None and hit[0] == st.st_size and hit[1] == st.st_mtime_ns:
                out.append(hit[2])
            else:
                d = compute(path)
                new.append((key, st.st_size, st.st_mtime_ns, d))
                out.append(d)
        if new:
            with self.db:
                self.db.execute("BEGIN")
                self.db.executemany("INSERT OR REPLACE INTO part_files VALUES (?, ?, ?, ?)",
                                    new)
        return out

    def finished(self, settings_digest: str, *, include_failed: bool = True
                 ) -> set[tuple[str, str]]:
        """``(part_digest, gripper_digest)`` of the pairs stored under these settings."""
        sql = "SELECT part_digest, gripper_digest FROM pairs WHERE settings_digest = ?"
        if not include_failed:
            sql += " AND status = 'ok'"
        return {(p, g) for p, g in self.db.execute(sql, (settings_digest,))}

    def forget_failed(self, keys: Sequence[PairKey]) -> int:
        """Delete the failed pairs among ``keys`` (to retry them), in one transaction;
        returns how many."""
        with self.db:
            self.db.execute("BEGIN")
            cur = self.db.executemany(
                "DELETE FROM pairs WHERE part_digest = ? AND gripper_digest = ? AND "
                "settings_digest = ? AND status = 'failed'",
                [(k.part_digest, k.gripper_digest, k.settings_digest) for k in keys])
        return cur.rowcount

    def write_pair(self, rec: PairRecord) -> bool:
        """Store one finished pair and its grasps in one transaction; False (and nothing
        written) if the key is already stored."""
        t0 = time.perf_counter()
        s, t, k = rec.summary, rec.timing, rec.key
        try:
            self.db.execute("BEGIN IMMEDIATE")
            try:
                cur = self.db.execute(
                    "INSERT INTO pairs (part_digest, gripper_digest, settings_digest, part_path,"
                    " part_name, gripper, gripper_spec, status, error, samples, collision_free,"
                    " executable, object_mass_kg, best_fit_error_mm, best_coverage,"
                    " best_hold_force_n, sim_tested, sim_held, sim_top1_success,"
                    " sim_top1_margin_n, gripper_s, prepare_s, plan_s, simulate_s, cpu_s, worker,"
                    " finished_at, summary_json)"
                    " VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                    (k.part_digest, k.gripper_digest, k.settings_digest, rec.part_path,
                     rec.part_name, rec.gripper, rec.gripper_spec, rec.status, rec.error,
                     s.get("samples"), s.get("collision_free"), s.get("executable"),
                     s.get("object_mass_kg"), s.get("best_fit_error_mm"),
                     s.get("best_coverage"), s.get("best_hold_force_n"),
                     s.get("sim_tested"), s.get("sim_held"), s.get("sim_top1_success"),
                     s.get("sim_top1_margin_n"), t.get("gripper_s"), t.get("prepare_s"),
                     t.get("plan_s"), t.get("simulate_s"), t.get("cpu_s"), rec.worker, time.time(),
                     json.dumps(s, sort_keys=True)))
            except sqlite3.IntegrityError:
                self.db.execute("ROLLBACK")
                return False
            pid = cur.lastrowid
            self.db.executemany(
                "INSERT INTO grasps VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                [(pid, g.rank, int(g.executable), int(g.collision_free), g.fit_error_mm,
                  g.coverage_min, g.hold_force_n, g.width_m, json.dumps(g.pose),
                  json.dumps(g.joints), json.dumps(g.coverage),
                  None if g.sim_success is None else int(g.sim_success), g.sim_margin_n,
                  g.sim_slip_mm) for g in rec.grasps])
            self.db.execute("COMMIT")
            return True
        except BaseException:
            if self.db.in_transaction:
                self.db.execute("ROLLBACK")
            raise
        finally:
            self.write_s += time.perf_counter() - t0

    # ------------------------------------------------------------------ reading

    def pairs(self, settings_digest: str | None = None) -> list[dict[str, Any]]:
        """Every stored pair as a dict of its columns (``summary_json`` parsed as
        ``summary``), in the order stored."""
        sql = "SELECT * FROM pairs"
        args: Sequence[str] = ()
        if settings_digest is not None:
            sql += " WHERE settings_digest = ?"
            args = (settings_digest,)
        cur = self.db.execute(sql + " ORDER BY id", args)
        names = [d[0] for d in cur.description]
        out = []
        for row in cur:
            d = dict(zip(names, row, strict=True))
            d["summary"] = json.loads(d.pop("summary_json") or "{}")
            out.append(d)
        return out

    def grasps(self, pair_id: int) -> list[dict[str, Any]]:
        cur = self.db.execute("SELECT * FROM grasps WHERE pair_id = ? ORDER BY rank", (pair_id,))
        names = [d[0] for d in cur.description]
        return [dict(zip(names, row, strict=True)) for row in cur]

    def settings(self) -> dict[str, dict[str, Any]]:
        return {d: json.loads(j) for d, j in self.db.execute("SELECT digest, json FROM settings")}

    def count(self) -> int:
        return int(self.db.execute("SELECT COUNT(*) FROM pairs").fetchone()[0])

    def iter_keys(self) -> Iterator[tuple[str, str, str]]:
        yield from self.db.execute(
            "SELECT part_digest, gripper_digest, settings_digest FROM pairs ORDER BY id")


def open_store(path: str | Path, *, readonly: bool = False) -> Store:
    return Store(path, readonly=readonly)
