"""Finger design for a family of parts: search the parameters of the built-in parallel-jaw
generator (:mod:`isfgrasp.builtin`) and score each candidate by a batch run.

A candidate's score is the mean over the parts of :func:`design_score`: 0 for a part without
an executable grasp, else ``1 - e / 2 mm`` with ``e`` the fit error of its best executable
grasp (capped at 2 mm, the finest outlier distance); with simulation also 0 when the top
grasp does not hold. Parameters are given in millimetres and degrees. The search is a grid
when every parameter has a step and the grid fits the budget, else optuna's TPE sampler
(seeded) with ``budget`` trials. The best candidate is written as a gripper package (URDF,
meshes, TOML), its finger bodies as STL in millimetres for printing, a JSON of every
candidate and a plot of the score over the parameters.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import logging
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .batch import BatchSettings, run_batch
from .builtin import (
    FlatPad,
    GroovePad,
    ParallelJawParams,
    VGroovePad,
    gripper_package_path,
    write_gripper_package,
)
from .errors import InputError, MissingExtraError
from .io import atomic_write_text
from .store import Store

__all__ = ["FAMILIES", "ParamRange", "parse_param", "build_params", "design_score",
           "DesignResult", "run_design"]

log = logging.getLogger(__name__)

#: Parameters per family (millimetres, degrees) and their defaults.
FAMILIES: dict[str, dict[str, float]] = {
    "groove": {"radius": 10.0, "depth": 4.0},
    "vgroove": {"angle": 90.0, "depth": 4.0},
    "flat": {"height": 16.0},
}
COMMON = {"pad_width": 16.0, "jaw_min": 10.0, "jaw_max": 30.0}
FIT_CAP_MM = 2.0


@dataclass(frozen=True)
class ParamRange:
    name: str
    lo: float
    hi: float
    step: float | None = None

    def grid(self) -> list[float]:
        assert self.step is not None
        n = int(math.floor((self.hi - self.lo) / self.step + 1e-9))
        return [round(self.lo + i * self.step, 10) for i in range(n + 1)]


def parse_param(text: str, family: str) -> ParamRange:
    """``NAME=LO:HI[:STEP]`` -> :class:`ParamRange` (checked against the family)."""
    m = re.fullmatch(r"([a-z_]+)=([^:]+):([^:]+)(?::([^:]+))?", text.strip())
    known = {**FAMILIES[family], **COMMON}
    if m is None:
        raise InputError(f"cannot read {text!r}", field="--param",
                         fix="write NAME=LO:HI or NAME=LO:HI:STEP, e.g. radius=6:14:1")
    name = m.group(1)
    if name not in known:
        raise InputError(f"unknown parameter {name!r} for family {family!r}", field="--param",
                         fix=f"use one of: {', '.join(known)}")
    try:
        lo, hi = float(m.group(2)), float(m.group(3))
        step = None if m.group(4) is None else float(m.group(4))
    except ValueError:
        raise InputError(f"{text!r}: LO, HI and STEP must be numbers", field="--param",
                         fix="e.g. radius=6:14:1") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi) or (
            step is not None and not step > 0):
        raise InputError(f"{text!r}: need LO <= HI and STEP > 0", field="--param",
                         fix="e.g. radius=6:14:1")
    return ParamRange(name, lo, hi, step)


def build_params(family: str, values: dict[str, float]) -> ParallelJawParams:
    """The generator's parameters for ``values`` (mm, degrees; others at their defaults);
    raises InputError for a gripper that cannot be built."""
    v = {**FAMILIES[family], **COMMON, **values}
    mm = 1e-3
    pad: GroovePad | VGroovePad | FlatPad
    if family == "groove":
        pad = GroovePad(radius=v["radius"] * mm, depth=v["depth"] * mm)
    elif family == "vgroove":
        pad = VGroovePad(included_angle=math.radians(v["angle"]), depth=v["depth"] * mm)
    else:
        pad = FlatPad(height=v["height"] * mm)
    text = json.dumps({"family": family, **{k: v[k] for k in sorted(v)}}, sort_keys=True)
    name = f"{family}-{hashlib.sha256(text.encode()).hexdigest()[:8]}"
    params = ParallelJawParams(name, pad, width_range=(v["jaw_min"] * mm, v["jaw_max"] * mm),
                               finger_width=v["pad_width"] * mm)
    return params


def design_score(row: dict[str, Any] | None, *, simulate: bool) -> float:
    """Score of one stored pair in [0, 1] (see the module docstring)."""
    if row is None or row["status"] != "ok" or not row["executable"]:
        return 0.0
    if simulate and not row["sim_top1_success"]:
        return 0.0
    err = row["best_fit_error_mm"]
    return 1.0 - min(float(err), FIT_CAP_MM) / FIT_CAP_MM


@dataclass(frozen=True)
class DesignResult:
    family: str
    candidates: list[dict[str, Any]]  # values, name, score, per_part, feasible
    best: dict[str, Any]
    method: str
    output: Path


def _evaluate(family: str, batch: list[dict[str, float]], parts: Sequence[Path],
              settings: BatchSettings, store: Path, cand_dir: Path, client: Any,
              workers: int) -> list[dict[str, Any]]:
    """Score a list of candidates with one batch run over all of them."""
    out: list[dict[str, Any]] = []
    specs: dict[int, str] = {}
    for i, values in enumerate(batch):
        entry: dict[str, Any] = {"values": values}
        try:
            params = build_params(family, values)
            specs[i] = str(gripper_package_path(params, cache_dir=cand_dir))
            entry["name"] = params.name
        except InputError as e:
            entry.update(name=None, feasible=False, score=0.0, error=str(e))
        out.append(entry)
    if specs:
        run_batch(list(parts), sorted(set(specs.values())), store, settings, client=client,
                  workers=workers)
        with Store(store, readonly=True) as st:
            rows = st.pairs(settings.digest())
        by_gripper: dict[str, dict[str, dict[str, Any]]] = {}
        for r in rows:
            by_gripper.setdefault(r["gripper"], {})[r["part_path"]] = r
        for i in specs:
            got = by_gripper.get(out[i]["name"], {})
            per = {Path(p).name: design_score(got.get(str(Path(p))),
                                              simulate=settings.simulate) for p in parts}
            out[i].update(feasible=True, score=float(np.mean(list(per.values()))),
                          per_part=per)
    return out


def run_design(parts: Sequence[str | Path], family: str, ranges: Sequence[ParamRange],
               output: str | Path, *, budget: int | None = None,
               settings: BatchSettings | None = None, workers: int = 2,
               scheduler: str | None = None, seed: int = 0, client: Any = None
               ) -> DesignResult:
    """Search the family's parameters, write the best gripper and the report to ``output``
    (a ``client`` of a running Dask cluster is used as is; else ``scheduler``'s, else a
    LocalCluster of ``workers`` processes)."""
    if family not in FAMILIES:
        raise InputError(f"unknown family {family!r}", field="--family",
                         fix=f"use one of: {', '.join(FAMILIES)}")
    if not ranges:
        raise InputError("no parameter to search", field="--param",
                         fix="give at least one NAME=LO:HI[:STEP]")
    names = [r.name for r in ranges]
    if len(set(names)) != len(names):
        raise InputError(f"a parameter is given twice: {names}", field="--param",
                         fix="give each parameter once")
    settings = settings or BatchSettings()
    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    store, cand_dir = out / "design.sqlite", out / "candidates"
    paths = [Path(p) for p in parts]
    grid_size = math.prod(len(r.grid()) for r in ranges) if all(r.step for r in ranges) else None
    if budget is not None and budget < 1:
        raise InputError(f"--budget must be >= 1, got {budget}", field="--budget",
                         fix="e.g. --budget 30")

    from distributed import Client

    from .batch import local_cluster

    own = client is None
    cluster = None if scheduler or not own else local_cluster(workers)
    if own:
        client = Client(scheduler or cluster)
    try:
        if grid_size is not None and (budget is None or grid_size <= budget):
            method = "grid"
            batch = [dict(zip(names, combo, strict=True))
                     for combo in itertools.product(*(r.grid() for r in ranges))]
            candidates = _evaluate(family, batch, paths, settings, store, cand_dir, client,
                                   workers)
        else:
            method = "optuna-tpe"
            candidates = _optuna(family, ranges, budget or 30, paths, settings, store,
                                 cand_dir, client, workers, seed)
    finally:
        if own:
            client.close()
        if cluster is not None:
            cluster.close()
    feasible = [c for c in candidates if c["feasible"]]
    if not feasible:
        raise InputError("no candidate in the ranges can be built", field="--param",
                         fix=f"see the errors in the candidates, e.g. {candidates[0]['error']}")
    best = max(feasible, key=lambda c: (c["score"], -_index(candidates, c)))
    _write_outputs(out, family, ranges, candidates, best, method, settings)
    return DesignResult(family, candidates, best, method, out)


def _index(candidates: list[dict[str, Any]], c: dict[str, Any]) -> int:
    return next(i for i, x in enumerate(candidates) if x is c)


def _optuna(family: str, ranges: Sequence[ParamRange], budget: int, parts: list[Path],
            settings: BatchSettings, store: Path, cand_dir: Path, client: Any, workers: int,
            seed: int) -> list[dict[str, Any]]:
    try:
        import optuna
    except ImportError:
        raise MissingExtraError("batch", "optuna") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize",
                                sampler=optuna.samplers.TPESampler(seed=seed))
    candidates: list[dict[str, Any]] = []
    while len(candidates) < budget:
        trials = [study.ask() for _ in range(min(workers, budget - len(candidates)))]
        batch = [{r.name: float(t.suggest_float(r.name, r.lo, r.hi, step=r.step))
                  for r in ranges} for t in trials]
        scored = _evaluate(family, batch, parts, settings, store, cand_dir, client, workers)
        for t, c in zip(trials, scored, strict=True):
            study.tell(t, c["score"])
        candidates += scored
    return candidates


def _write_outputs(out: Path, family: str, ranges: Sequence[ParamRange],
                   candidates: list[dict[str, Any]], best: dict[str, Any], method: str,
                   settings: BatchSettings) -> None:
    import trimesh

    params = build_params(family, best["values"])
    toml = write_gripper_package(params, out / "gripper")
    from .gripper import load_gripper

    g = load_gripper(toml)
    printed = []
    for f in g.fingers:
        mesh = trimesh.load(out / "gripper" / "meshes" / f"{f.link}.stl", force="mesh")
        assert isinstance(mesh, trimesh.Trimesh)
        mesh.apply_scale(1000.0)  # printers take millimetres
        if not mesh.is_watertight:
            log.warning("finger body %s is not watertight; check it before printing", f.link)
        target = out / "print" / f"{f.link}_mm.stl"
        target.parent.mkdir(parents=True, exist_ok=True)
        mesh.export(target)
        printed.append(str(target.relative_to(out)))
    doc = {"format": "isfgrasp.design/1", "family": family, "method": method,
           "score": "mean over parts: 0 without an executable grasp, else 1 - fit error / 2 mm"
                    + (" (0 if the simulated top grasp fails)" if settings.simulate else ""),
           "ranges": [dataclasses.asdict(r) for r in ranges], "settings": settings.as_dict(),
           "best": best, "gripper": str(toml.relative_to(out)), "print": printed,
           "candidates": candidates}
    atomic_write_text(out / "design.json", json.dumps(doc, indent=1) + "\n")
    _plot(out / "score.png", ranges, candidates, best)


def _plot(path: Path, ranges: Sequence[ParamRange], candidates: list[dict[str, Any]],
          best: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    feas = [c for c in candidates if c["feasible"]]
    score = np.array([c["score"] for c in feas])
    if len(ranges) == 2:
        fig, ax = plt.subplots(figsize=(6, 5))
        a, b = ranges[0].name, ranges[1].name
        sc = ax.scatter([c["values"][a] for c in feas], [c["values"][b] for c in feas],
                        c=score, cmap="viridis", vmin=0, vmax=1, s=60)
        ax.scatter([best["values"][a]], [best["values"][b]], marker="*", s=300,
                   facecolor="none", edgecolor="red", label="best")
        fig.colorbar(sc, ax=ax, label="score")
        ax.set_xlabel(f"{a} (mm/deg)")
        ax.set_ylabel(f"{b} (mm/deg)")
        ax.legend()
        axes = [ax]
    else:
        fig, axs = plt.subplots(1, len(ranges), figsize=(5 * len(ranges), 4), squeeze=False)
        axes = list(axs.flat)
        for ax, r in zip(axes, ranges, strict=True):
            x = np.array([c["values"][r.name] for c in feas])
            order = np.argsort(x, kind="stable")
            ax.plot(x[order], score[order], "o-" if len(ranges) == 1 else "o")
            ax.axvline(best["values"][r.name], color="red", ls="--", label="best")
            ax.set_xlabel(f"{r.name} (mm/deg)")
            ax.set_ylabel("score")
            ax.set_ylim(-0.02, 1.02)
            ax.legend()
    axes[0].set_title(f"Design score over the parameters ({len(feas)} candidates)")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
