"""The contact score against closed forms on the r = 10 mm cylinder with groove-y10, whose
grooves are r = 10 mm: a matched fit scores (near) zero with full coverage, a finger moved
clear adds the truncation times its share of the samples, and the joints written to the
grasps file put every finger just off the surface (exact trimesh distances)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from conftest import GROOVE_AXIS_Q, cylinder_grasp_pose, finger_clearances
from isfgrasp.fitting import finger_set
from isfgrasp.io import grasps_document, write_grasps
from isfgrasp.objects import object_from_mesh
from isfgrasp.planner import PlanConfig, Planner
from isfgrasp.score import contact_score

TAU = 0.0015


def test_matched_groove_scores_near_zero_with_full_coverage(groove_y10, cylinder_scene) -> None:
    """Grooves exactly on the cylinder: every sample faces the surface it lies on, so the
    only residual is the tangent planes of the object samples (1.5 mm apart on r = 10 mm:
    a sagitta of at most ~0.06 mm)."""
    _, _, index = cylinder_scene
    fs = finger_set(groove_y10, 4, spacing=0.0012)
    sc = contact_score(index, groove_y10, fs, cylinder_grasp_pose(), np.array([GROOVE_AXIS_Q]),
                       truncation=TAU)
    assert sc.score < 0.06e-3, sc.score
    assert np.all(sc.per_finger < 0.06e-3)
    assert np.all(sc.in_contact > 0.99), sc.in_contact
    # the clearance is where the fingers should sit: opened by it, still ~zero; not
    # opened, the clearance itself is the residual
    opened = contact_score(index, groove_y10, fs, cylinder_grasp_pose(),
                           np.array([GROOVE_AXIS_Q + 0.0003]), truncation=TAU,
                           clearance=0.0003)
    closed = contact_score(index, groove_y10, fs, cylinder_grasp_pose(),
                           np.array([GROOVE_AXIS_Q]), truncation=TAU, clearance=0.0003)
    assert opened.score < 0.08e-3
    assert abs(closed.score - 0.0003) < 0.06e-3


def test_one_finger_moved_3_mm_off_adds_truncation_times_its_share(groove_y10,
                                                                    cylinder_scene) -> None:
    """Finger 1's samples moved 3 mm along the closing axis, away from the cylinder. By
    hand: a sample now ``rho - R`` from the surface (``rho`` its distance from the axis)
    counts ``min(rho - R, 1.5 mm)``; most are beyond the truncation, those near the
    groove's rims (normals almost along the motion's tangent) stay closer. The score
    rises by the truncation times the share of the uncovered samples plus the remaining
    residuals of the others over all samples; finger 0 is untouched."""
    _, _, index = cylinder_scene
    g = groove_y10
    fs = finger_set(g, 4, spacing=0.0012)
    T, q = cylinder_grasp_pose(), np.array([GROOVE_AXIS_Q])
    before = contact_score(index, g, fs, T, q, truncation=TAU)
    rows = fs.finger_of_row == 1
    assert abs(rows.mean() - 0.5) < 0.02  # mirror-image fingers
    # move finger 1's samples 3 mm along the object x axis (the closing axis), outwards
    M1 = T @ g.table.link_poses(q)[fs.finger_links[1]]
    side = np.sign((fs.points[rows] @ M1[:3, :3].T + M1[:3, 3])[:, 0].mean())
    away = M1[:3, :3].T @ np.array([side, 0.0, 0.0])
    pts = fs.points.copy()
    pts[rows] += 0.003 * away
    after = contact_score(index, g, replace(fs, points=pts), T, q, truncation=TAU)
    world = pts[rows] @ M1[:3, :3].T + M1[:3, 3]
    gap = np.hypot(world[:, 0], world[:, 1]) - 0.010  # cylinder about the object z axis
    uncovered = gap >= TAU
    assert uncovered.mean() > 0.7
    n = len(fs.points)
    expected_rise = (TAU * uncovered.sum() + gap[~uncovered].sum()) / n - before.per_finger[1] / 2
    assert abs((after.score - before.score) - expected_rise) < 0.03e-3
    assert abs(after.per_finger[1] - (TAU * uncovered.mean() + gap[~uncovered].sum() / len(gap))
               ) < 0.06e-3
    assert after.per_finger[0] == before.per_finger[0]
    assert abs(after.in_contact[1] - (~uncovered).mean()) < 0.05


def test_file_joints_put_each_finger_just_off_the_surface(groove_y10, cylinder_scene,
                                                          tmp_path: Path) -> None:
    """Plan on the cylinder, write the grasps file, read pose and joints back and measure
    each finger link's least signed distance to the mesh exactly (trimesh): within 0.1 mm
    of the settle clearance (0.25 mm off), none deeper than the collision tolerance; the
    file's contact score and fit error are those of that pose."""
    mesh, _, _ = cylinder_scene
    g = groove_y10
    cfg = PlanConfig(samples=12, seed=0)
    planner = Planner(g, cfg)
    result = planner.plan(object_from_mesh(mesh))
    assert result.grasps
    write_grasps(tmp_path / "g.json", grasps_document(result, g, object_path=None, scale=1.0))
    doc = json.loads((tmp_path / "g.json").read_text())
    top = doc["grasps"][0]
    assert top["coverage"] and min(top["coverage"].values()) > 0.9
    assert top["contact_score_mm"] < 0.1
    for e in doc["grasps"][:3]:
        T = np.array(e["pose"])
        q = np.array([e["joints"][n] for n in g.joint_names])
        gaps = finger_clearances(g, T, q, mesh)
        assert np.all(gaps >= -cfg.collision_tolerance), gaps
        assert np.all(np.abs(gaps - cfg.clearance) <= 0.0001), gaps
        scene = result.scene
        sc = contact_score(scene.index, g, scene.fingers, T, q, truncation=cfg.score_truncation,
                           clearance=cfg.clearance)
        assert abs(sc.score * 1e3 - e["contact_score_mm"]) < 1e-6
