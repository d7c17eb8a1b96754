"""Physics check of planned grasps: a MuJoCo lift-and-shake test with force margin.

Needs the ``sim`` extra (``pip install 'isfgrasp[sim]'``: ``mujoco`` and ``coacd``); a
missing package raises :class:`~isfgrasp.errors.MissingExtraError` when a simulation is
run, not on import. Modules:

- :mod:`~isfgrasp.sim.decomposition`: convex decomposition with the groove-fill check, cached.
- :mod:`~isfgrasp.sim.mjcf`: the MuJoCo model of a gripper and an object.
- :mod:`~isfgrasp.sim.trial`: one lift-and-shake trial at one grip force.
- :mod:`~isfgrasp.sim.lift`: the test of one grasp and its force margin by bisection.
- :mod:`~isfgrasp.sim.simulate`: every grasp of a grasps file.
- :mod:`~isfgrasp.sim.report`: the ``isfgrasp.simreport/1`` JSON report.
- :mod:`~isfgrasp.sim.image`: a PNG of the grasps at the end of the lift test.

Example::

    from isfgrasp.sim import simulate_grasps, write_sim_report
    report = simulate_grasps("grasps.json", top=5)
    write_sim_report(report, "report.json")
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "simulate_grasps": "simulate", "resolve_gripper": "simulate",
    "run_lift_test": "lift", "lift_test": "lift", "force_margin": "lift", "LiftResult": "lift",
    "setup_grasp": "trial", "run_trial": "trial", "settle_on_table": "trial",
    "TrialResult": "trial", "GraspSetup": "trial",
    "SimConfig": "config",
    "SimReport": "report", "GraspSimResult": "report", "write_sim_report": "report",
    "report_dict": "report",
    "SimModel": "mjcf", "build_model": "mjcf",
    "ConvexDecomposition": "decomposition", "decompose": "decomposition",
    "convex_fill": "decomposition",
    "render_sim_grasps": "image",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'isfgrasp.sim' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
