"""What the closing fingers do to a part lying on the table: the first to touch pushes it.

The fingers of a jaw close together, so unless the part sits exactly in the middle one of
them touches first and pushes it across the table until the other arrives (a camera's
cloud, or a completed hidden side, puts the far surface a millimetre or more off). Two
things decide whether the part is still where the plan holds it when the second finger
arrives:

- **The lean** (:func:`push_lean`). A finger pushing along its closing direction ``c`` on
  contacts whose inward normals ``m`` lean from ``c`` in the table's plane by ``phi``
  pushes the part straight only while the lean stays inside the friction cone,
  ``|phi| <= atan(mu)``. Past it the finger slides along the part's surface and the part
  moves off at ``|phi| - atan(mu)`` from the closing direction.
- **The pad's end** (:func:`pad_offsets`). Pushed sideways, a part held at the end of a
  pad, across the closing direction and the approach, slides off it: in MuJoCo the parts
  that slipped from the hand after closing moved several millimetres along the pad first
  (docs/cell.md).

The cell ranks a grasp one risk lower for either (``CellConfig.rank_push``,
``CellConfig.rank_pad_end``); neither rejects it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from .gripper import Gripper
    from .hold import Contacts

__all__ = ["PAD_END", "pad_offsets", "push_lean", "pushes_sideways", "at_pad_end"]

Array = NDArray[np.float64]
PAD_END = 0.75  # a contact centroid past this share of the pad's half-length is at its end


def push_lean(contacts: Contacts, up: Array) -> Array:
    """Per finger, the angle (radians, 0-pi) in the table's plane between the finger's
    closing direction and the mean inward normal of its contacts; ``up`` is the table's
    normal (object frame). 0 for a finger without contacts or one that closes along
    ``up``."""
    up = np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    out = np.zeros(len(contacts.points))
    for i, (nrm, vel) in enumerate(zip(contacts.normals, contacts.velocity, strict=True)):
        if len(nrm) == 0:
            continue
        c = vel.sum(axis=2).mean(axis=0)  # closing motion of the contacts, all joints
        m = -nrm.mean(axis=0)
        c = c - (c @ up) * up
        m = m - (m @ up) * up
        nc, nm = float(np.linalg.norm(c)), float(np.linalg.norm(m))
        if nc < 1e-9 or nm < 1e-9:
            continue
        out[i] = math.acos(float(np.clip(c @ m / (nc * nm), -1.0, 1.0)))
    return out


def pushes_sideways(contacts: Contacts, up: Array, friction: float) -> bool:
    """Whether some finger touching first would push the part off its closing line: its
    lean (:func:`push_lean`) is past the friction angle ``atan(friction)``."""
    return bool(np.any(push_lean(contacts, up) > math.atan(friction)))


def pad_offsets(gripper: Gripper, gripper2object: Array, q: Array,
                contacts: Contacts) -> Array:
    """Per finger, where its contacts' centroid lies along the pad's lateral axis (across
    the finger's patch normal and the gripper's approach), as a share of the pad's
    half-length there from the patch centroid: 0 in the middle, 1 at the end, more past
    it. 0 for a finger without contacts or whose patch normal lies along the approach."""
    T = np.asarray(gripper2object, dtype=np.float64)
    a = np.asarray(gripper.approach, dtype=np.float64)
    out = np.zeros(len(gripper.fingers))
    for i, ((P, N), centre, pts) in enumerate(zip(
            gripper.finger_points(q), gripper.contact_centroids(q), contacts.points,
            strict=True)):
        if len(pts) == 0:
            continue
        lateral = np.cross(N.mean(axis=0), a)
        norm = float(np.linalg.norm(lateral))
        if norm < 1e-6:
            continue
        lateral /= norm
        half = float(np.max(np.abs((P - centre) @ lateral)))
        local = (np.asarray(pts).mean(axis=0) - T[:3, 3]) @ T[:3, :3]  # base frame
        out[i] = abs(float((local - centre) @ lateral)) / max(half, 1e-9)
    return out


def at_pad_end(gripper: Gripper, gripper2object: Array, q: Array, contacts: Contacts) -> bool:
    """Whether some finger holds the part at its pad's end: the contacts' centroid lies
    past :data:`PAD_END` of the pad's half-length (:func:`pad_offsets`)."""
    return bool(np.any(pad_offsets(gripper, gripper2object, q, contacts) > PAD_END))
