"""Diagnostic: ``bench_cell.py``'s single parts with the hidden side known -- what a perfect
completion would give.

Each view set's completion is replaced by the true mesh's surface where the views did not
see (samples of the posed mesh every ``spacing``, kept by the same test as a completion's
reflections: where no camera saw free space, above the table, not within ``2.5 spacing``
of a seen point, within 2 cm of the part's seen points), with the mesh's normals.
``--no-noise`` also renders the views without depth noise. Everything else is
``bench_cell.py`` (its arguments pass through; ``--skip-clutter`` is implied). The
difference from ``bench_cell.py``'s single parts bounds what a better completion (and a
noiseless camera) could add to the top-1 hold rate.

Usage: ``python benchmarks/bench_cell_oracle.py [--no-noise] [bench_cell arguments]
--out DIR`` (writes ``DIR/cell.md`` and ``cell.json``).
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Any

import numpy as np

import bench_cell  # this folder
import isfgrasp.cell as cell_module
from isfgrasp.tabletop import height

_truth: dict[str, Any] = {}
_render = bench_cell.render_views


def _render_noting_the_mesh(meshes: Any, config: Any, seed: int = 0) -> Any:
    import trimesh

    _truth["mesh"] = trimesh.util.concatenate(list(meshes))
    if _truth.get("no_noise"):
        config = dataclasses.replace(config, noise_std=0.0)
    return _render(meshes, config, seed=seed)


def _true_hidden_side(sp: Any, sn: Any, table: Any, seen: Any, cfg: Any) -> Any:
    import trimesh
    from pykdtree.kdtree import KDTree

    mesh = _truth["mesh"]
    spacing = cfg.plan.spacing
    n = int(mesh.area / spacing ** 2) + 100
    p, face = trimesh.sample.sample_surface_even(mesh, n, radius=0.7 * spacing, seed=0)
    d, _ = KDTree(np.ascontiguousarray(sp)).query(np.ascontiguousarray(p), k=1)
    d = np.asarray(d, dtype=np.float64).ravel()
    keep = ((d < 0.02) & (d >= 2.5 * spacing) & (height(table, p) > 0)
            & ~seen.free(p, tolerance=cfg.unseen_tolerance))
    return (np.ascontiguousarray(p[keep]), np.ascontiguousarray(mesh.face_normals[face][keep]),
            0.0)


def main() -> None:
    argv = sys.argv[1:]
    _truth["no_noise"] = "--no-noise" in argv
    argv = [a for a in argv if a != "--no-noise"]
    if "--skip-clutter" not in argv:
        argv.append("--skip-clutter")
    bench_cell.render_views = _render_noting_the_mesh  # type: ignore[assignment]
    cell_module._complete = _true_hidden_side  # type: ignore[assignment]
    sys.argv = [sys.argv[0], *argv]
    bench_cell.main()


if __name__ == "__main__":
    main()
