"""isfgrasp: grasp planning for customized grippers by iterative surface fitting (ISF).

The public API, piece by piece::

    from isfgrasp import load_gripper, load_object, Planner, PlanConfig
    gripper = load_gripper("my_gripper.gripper.toml")
    part = load_object("part.stl", units="mm")
    result = Planner(gripper, PlanConfig(samples=60, seed=0)).plan(part)
    best = result.grasps[0]          # best.gripper2object (4, 4), best.joints (k,)

Names are imported lazily, so ``import isfgrasp`` is cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {
    # loading
    "load_gripper": "gripper", "Gripper": "gripper", "Finger": "gripper",
    "gripper_from_urdf": "gripper",
    "builtin_names": "builtin", "builtin_gripper_path": "builtin",
    "load_object": "objects", "object_from_mesh": "objects", "object_from_points": "objects",
    "ObjectData": "objects", "PreparedObject": "objects", "prepare_object": "objects",
    # ISF / IPFO
    "FitConfig": "fitting", "FitResult": "fitting", "IPFOResult": "fitting",
    "ObjectIndex": "fitting", "FingerSet": "fitting", "Correspondences": "fitting",
    "index_object": "fitting", "finger_set": "fitting", "correspond": "fitting",
    "palm_step": "fitting", "finger_step": "fitting", "ipfo": "fitting", "isf": "fitting",
    # sampling, collision, quality
    "RegretSampler": "sampling", "kmeans_centres": "sampling", "start_pose": "sampling",
    "Collider": "collision", "CollisionReport": "collision",
    "settle": "quality", "coverage": "quality", "fit_statistics": "quality",
    # planner and output
    "Planner": "planner", "PlanConfig": "planner", "PlanResult": "planner", "Grasp": "planner",
    "Scene": "planner", "plan_grasps": "planner",
    "grasps_document": "io", "write_grasps": "io", "read_grasps": "io",
    # errors
    "IsfgraspError": "errors", "InputError": "errors", "GripperFormatError": "errors",
    "ObjectFormatError": "errors", "GraspFileError": "errors", "MissingExtraError": "errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'isfgrasp' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
