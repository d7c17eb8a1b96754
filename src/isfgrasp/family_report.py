"""Compare grippers across a family of parts from a batch store: an HTML page (plots
embedded as PNG) and, optionally, one PNG with every plot.

Per gripper: the share of parts with an executable grasp, the distribution of the best
contact coverage (the largest, over a part's executable grasps, of the smallest finger
coverage), the grip force needed to hold (the least predicted holding force over a part's
executable grasps), with simulation the hold rate of the top grasp and its force margin,
and the parts on which the grippers disagree most.
"""

from __future__ import annotations

import base64
import html
import io
import logging
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .io import atomic_write_text
from .store import Store

__all__ = ["FamilyTable", "load_family", "write_report", "part_score"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FamilyTable:
    """The stored pairs of one settings digest, by gripper and part.

    ``pairs[gripper][part_digest]`` is the pair's row (see :meth:`Store.pairs`);
    ``part_names[part_digest]`` the part's file name.
    """

    grippers: list[str]
    part_names: dict[str, str]
    pairs: dict[str, dict[str, dict[str, Any]]]
    settings: dict[str, Any]
    settings_digest: str
    simulated: bool


def part_score(row: dict[str, Any] | None) -> float:
    """0 without an executable grasp (or a failed pair), else the best coverage (0..1]."""
    if row is None or row["status"] != "ok" or not row["executable"]:
        return 0.0
    return float(row["best_coverage"] or 0.0)


def load_family(store: Store, settings_digest: str | None = None) -> FamilyTable:
    """Read the pairs of one settings digest (default: the one with the most pairs)."""
    counts = Counter(d for _, _, d in store.iter_keys())
    if not counts:
        raise InputError("the store holds no pairs", path=store.path,
                         fix="run 'isfgrasp batch ... --store' first")
    if settings_digest is None:
        settings_digest = counts.most_common(1)[0][0]
        if len(counts) > 1:
            log.warning("the store holds pairs of %d settings; reporting the %d pairs of %s "
                        "(choose with --settings)", len(counts), counts[settings_digest],
                        settings_digest)
    elif settings_digest not in counts:
        raise InputError(f"no pairs with settings {settings_digest!r}; stored: "
                         f"{', '.join(counts)}", path=store.path, field="--settings",
                         fix="give one of the stored settings digests")
    pairs: dict[str, dict[str, dict[str, Any]]] = {}
    names: dict[str, str] = {}
    for row in store.pairs(settings_digest):
        pairs.setdefault(row["gripper"], {})[row["part_digest"]] = row
        names[row["part_digest"]] = row["part_name"]
    settings = store.settings().get(settings_digest, {})
    return FamilyTable(sorted(pairs), names, pairs, settings, settings_digest,
                       bool(settings.get("simulate")))


def _colors(n: int) -> list[Any]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def _values(fam: FamilyTable, g: str, column: str) -> np.ndarray:
    v = [r[column] for r in fam.pairs[g].values() if r["status"] == "ok"
         and r[column] is not None]
    return np.asarray(v, dtype=np.float64)


def _executable_share(fam: FamilyTable, ax: Any) -> None:
    share = [np.mean([r["status"] == "ok" and (r["executable"] or 0) > 0
                      for r in fam.pairs[g].values()]) for g in fam.grippers]
    ax.bar(fam.grippers, share, color=_colors(len(fam.grippers)))
    for i, s in enumerate(share):
        ax.text(i, s + 0.02, f"{s:.0%}", ha="center")
    ax.set_ylim(0, 1.12)
    ax.set_ylabel("share of parts")
    ax.set_title("Parts with an executable grasp")


def _distribution(fam: FamilyTable, ax: Any, column: str, title: str, ylabel: str,
                  log_scale: bool = False) -> None:
    data = [_values(fam, g, column) for g in fam.grippers]
    colors = _colors(len(fam.grippers))
    rng = np.random.default_rng(0)
    for i, (d, c) in enumerate(zip(data, colors, strict=True)):
        if len(d):
            ax.boxplot([d], positions=[i], widths=0.5, showfliers=False,
                       medianprops={"color": "black"})
            ax.scatter(i + rng.uniform(-0.15, 0.15, len(d)), d, s=14, color=c, zorder=3)
        else:
            ax.text(i, 0.5, "none", ha="center", transform=ax.get_xaxis_transform())
    ax.set_xticks(range(len(fam.grippers)), fam.grippers)
    ax.set_xlim(-0.6, len(fam.grippers) - 0.4)
    if log_scale and any(len(d) and np.all(d > 0) for d in data):
        ax.set_yscale("log")
    ax.set_ylabel(ylabel)
    ax.set_title(title)


def _sim_rate(fam: FamilyTable, ax: Any) -> None:
    rate = []
    for g in fam.grippers:
        tested = [r["sim_top1_success"] for r in fam.pairs[g].values()
                  if r["sim_top1_success"] is not None]
        rate.append(float(np.mean(tested)) if tested else 0.0)
    ax.bar(fam.grippers, rate, color=_colors(len(fam.grippers)))
    for i, s in enumerate(rate):
        ax.text(i, s + 0.02, f"{s:.0%}", ha="center")
    ax.set_ylim(0, 1.12)
    ax.set_ylabel("share of simulated top-1 grasps")
    ax.set_title("Simulated: top grasp holds (lift and shake)")


def disagreement(fam: FamilyTable, top: int = 10) -> list[tuple[str, float, list[float]]]:
    """Parts ranked by the spread (max - min) of :func:`part_score` over the grippers:
    ``(part name, spread, score per gripper)``."""
    rows = []
    for pd, name in fam.part_names.items():
        scores = [part_score(fam.pairs[g].get(pd)) for g in fam.grippers]
        rows.append((name, max(scores) - min(scores), scores))
    rows.sort(key=lambda r: (-r[1], r[0]))
    return rows[:top]


def _disagreement_plot(fam: FamilyTable, ax: Any) -> None:
    rows = disagreement(fam)
    m = np.array([r[2] for r in rows]) if rows else np.zeros((0, len(fam.grippers)))
    im = ax.imshow(m, vmin=0, vmax=1, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(fam.grippers)), fam.grippers)
    ax.set_yticks(range(len(rows)), [f"{r[0]} ({r[1]:.2f})" for r in rows])
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            ax.text(j, i, f"{m[i, j]:.2f}", ha="center", va="center",
                    color="white" if m[i, j] < 0.5 else "black", fontsize=8)
    ax.figure.colorbar(im, ax=ax, label="best coverage (0: no executable grasp)")
    ax.set_title("Parts where the grippers disagree most (spread)")


def _panels(fam: FamilyTable) -> list[tuple[str, str, Callable[[Any], None]]]:
    panels: list[tuple[str, str, Callable[[Any], None]]] = [
        ("executable", "Share of the parts on which the planner found at least one executable "
         "grasp (collision-free, opposing contacts, predicted to hold at half the grip force).",
         lambda ax: _executable_share(fam, ax)),
        ("coverage", "Best contact coverage per part: over its executable grasps, the largest "
         "smallest-finger share of the contact patch within 1.5 mm of the surface.",
         lambda ax: _distribution(fam, ax, "best_coverage", "Best contact coverage",
                                  "coverage (fraction of patch)")),
        ("hold", "Grip force per finger the best-holding executable grasp needs to hold the "
         "part's weight in every direction (lower is better).",
         lambda ax: _distribution(fam, ax, "best_hold_force_n", "Grip force needed to hold",
                                  "N per finger", log_scale=True)),
    ]
    if fam.simulated:
        panels += [
            ("sim_rate", "Share of parts whose top grasp held in the MuJoCo lift-and-shake "
             "test.", lambda ax: _sim_rate(fam, ax)),
            ("sim_margin", "Force margin of the top grasp (least grip force that still holds "
             "in simulation; lower is better).",
             lambda ax: _distribution(fam, ax, "sim_top1_margin_n",
                                      "Simulated force margin (top grasp)", "N per finger",
                                      log_scale=True)),
        ]
    panels.append(("disagree", "Parts with the largest spread of the per-part score over the "
                   "grippers; score = best coverage, 0 without an executable grasp.",
                   lambda ax: _disagreement_plot(fam, ax)))
    return panels


def _png(draw: Callable[[Any], None], n_grippers: int) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 * n_grippers + 3.0), 4.0), dpi=100)
    try:
        draw(ax)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        return buf.getvalue()
    finally:
        plt.close(fig)


def _summary_rows(fam: FamilyTable) -> list[list[str]]:
    out = []
    for g in fam.grippers:
        rows = list(fam.pairs[g].values())
        ok = [r for r in rows if r["status"] == "ok"]
        ex = [r for r in ok if (r["executable"] or 0) > 0]
        cov = _values(fam, g, "best_coverage")
        hold = _values(fam, g, "best_hold_force_n")
        line = [g, str(len(rows)), str(len(rows) - len(ok)), f"{len(ex) / max(len(rows), 1):.0%}",
                f"{np.median(cov):.2f}" if len(cov) else "-",
                f"{np.median(hold):.3g}" if len(hold) else "-"]
        if fam.simulated:
            t = [r["sim_top1_success"] for r in ok if r["sim_top1_success"] is not None]
            mar = _values(fam, g, "sim_top1_margin_n")
            line += [f"{np.mean(t):.0%}" if t else "-",
                     f"{np.median(mar):.3g}" if len(mar) else "-"]
        out.append(line)
    return out


def write_report(store_path: str | Path, output: str | Path, *, png: str | Path | None = None,
                 settings_digest: str | None = None) -> Path:
    """Write the HTML comparison (and with ``png`` one PNG of all plots)."""
    with Store(store_path, readonly=True) as st:
        fam = load_family(st, settings_digest)
        failures = [(r["part_name"], r["gripper"], r["error"]) for g in fam.grippers
                    for r in fam.pairs[g].values() if r["status"] == "failed"]
    panels = _panels(fam)
    head = ["gripper", "parts", "failed", "executable", "median best coverage",
            "median hold force (N)"]
    if fam.simulated:
        head += ["sim top-1 holds", "median sim margin (N)"]
    esc = html.escape
    table = ("<table><tr>" + "".join(f"<th>{esc(h)}</th>" for h in head) + "</tr>"
             + "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>"
                       for r in _summary_rows(fam)) + "</table>")
    figures = []
    for name, caption, draw in panels:
        data = base64.b64encode(_png(draw, len(fam.grippers))).decode("ascii")
        figures.append(f'<figure id="{name}"><img alt="{esc(name)}" '
                       f'src="data:image/png;base64,{data}"><figcaption>{esc(caption)}'
                       "</figcaption></figure>")
    fail_html = ("<h2>Failed pairs</h2><ul>" + "".join(
        f"<li>{esc(p)} x {esc(g)}: {esc(str(e))}</li>" for p, g, e in failures) + "</ul>"
        if failures else "")
    s = fam.settings
    settings_line = ", ".join(f"{k} {v}" for k, v in sorted(s.items()) if v is not None)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>isfgrasp: grippers across a family</title>
<style>body{{font-family:sans-serif;margin:2em;max-width:1100px}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:4px 8px}}
figure{{margin:1.5em 0}}img{{max-width:100%}}figcaption{{color:#444}}</style></head>
<body><h1>Grippers across {len(fam.part_names)} parts</h1>
<p>Store {esc(str(store_path))}, settings {esc(fam.settings_digest)}: {esc(settings_line)}.</p>
{table}
{''.join(figures)}
{fail_html}
</body></html>
"""
    out = atomic_write_text(output, page)
    if png is not None:
        _composite_png(panels, Path(png), len(fam.grippers))
    return out


def _composite_png(panels: list[tuple[str, str, Callable[[Any], None]]], path: Path,
                   n_grippers: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 2
    rows = (len(panels) + 1) // cols
    w = max(5.0, 1.2 * n_grippers + 3.0)
    fig, axes = plt.subplots(rows, cols, figsize=(cols * w, rows * 4.0), dpi=100, squeeze=False)
    try:
        for ax, (_, _, draw) in zip(axes.flat, panels, strict=False):
            draw(ax)
        for ax in list(axes.flat)[len(panels):]:
            ax.set_visible(False)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_bytes(buf.getvalue())
        tmp.replace(path)
    finally:
        plt.close(fig)
