"""Planner settings as data: range checks, and the settings file of ``isfgrasp plan --config``.

Every field of :class:`~isfgrasp.planner.PlanConfig` and :class:`~isfgrasp.fitting.FitConfig`
has a type and a range here (:data:`PLAN_FIELDS`, :data:`FIT_FIELDS`); ``validate()`` of
both classes goes through :func:`check_fields`, so a setting from Python, a TOML file, a
grasps file or the command line is refused with the same :class:`~isfgrasp.errors.InputError`.

A settings file is TOML with any PlanConfig field at the top level and the FitConfig fields
in a ``[fit]`` table; unknown keys are an error; ``"none"`` stands for None (TOML has no
null). :func:`config_to_dict` gives the same
layout, which the grasps file records under ``settings.plan`` so that a run can be
repeated from it (``isfgrasp plan --replan grasps.json``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import InputError
from .validate import MAX_COORDINATE_M, MAX_PLAN_SAMPLES, MAX_TOML_BYTES, input_file

if TYPE_CHECKING:
    from .planner import PlanConfig

__all__ = ["PLAN_FIELDS", "FIT_FIELDS", "check_fields", "config_to_dict", "config_from_dict",
           "load_config", "dumps_toml"]

# name: (kind, low, high, low inclusive); kind "int", "float", "float?" (None allowed),
# "point?" (None or 3 floats), or a tuple of allowed strings
Range = tuple[Any, float, float, bool]
PLAN_FIELDS: dict[str, Range] = {
    "samples": ("int", 1, MAX_PLAN_SAMPLES, True),
    "clusters": ("int", 1, 10_000, True),
    "gamma": ("float", 0.0, 1e6, True),
    "seed": ("int", 0, 2**63 - 1, True),
    "spacing": ("float", 1e-4, 0.05, True),
    "clearance": ("float", 0.0, 0.01, True),
    "collision_tolerance": ("float", 0.0, 0.01, True),
    "min_coverage": ("float", 0.0, 1.0, True),
    "preferred_coverage": ("float", 0.0, 1.0, True),
    "coverage_distance": ("float", 0.0, 0.05, False),
    "merge_distance": ("float", 0.0, 1.0, True),
    "merge_angle_deg": ("float", 0.0, 180.0, True),
    "viewpoint": ("point?", -MAX_COORDINATE_M, MAX_COORDINATE_M, True),
    "hidden_side": (("mirror", "none"), 0, 0, True),
    "collision_spacing": ("float", 1e-4, 0.05, True),
    "orientation_candidates": ("int", 1, 32, True),
    "finger_spacing": ("float?", 1e-4, 0.05, True),
    "grip_force": ("float", 0.0, 1e6, False),
    "hold_safety": ("float", 1.0, 1e6, True),
    "friction": ("float", 0.0, 100.0, False),
    "density": ("float", 0.0, 1e6, False),
    "object_mass": ("float?", 0.0, 1e6, False),
    "contact_distance": ("float", 0.0, 0.05, False),
    "rank_by": (("hold", "fit"), 0, 0, True),
    "score_truncation": ("float", 0.0, 0.05, False),
    "axis_starts": ("float", 0.0, 1.0, True),
    "local_starts": ("float", 0.0, 1.0, True),
    "matched_starts": ("float", 0.0, 1.0, True),
    "refit": ("bool", 0, 0, True),
    "seed_starts": ("float", 0.0, 1.0, True),
}
FIT_FIELDS: dict[str, Range] = {
    "alpha": ("float", 0.0, 1e6, True),
    "delta_e": ("float", 0.0, 1.0, True),
    "levels": ("int", 1, 10, True),
    "max_iterations": ("int", 1, 100_000, True),
    "tolerance": ("float", 0.0, 1.0, True),
    "outlier_distance": ("float", 0.0, 0.1, False),
    "normal_cos": ("float", -1.0, 1.0, True),
    "penetration_weight": ("float", 0.0, 1e6, False),
    "ipfo_max_iterations": ("int", 1, 10_000, True),
    "min_pairs": ("int", 1, 100_000, True),
}


def _real(v: Any) -> bool:
    return (isinstance(v, int | float) and not isinstance(v, bool)
            and math.isfinite(float(v)))


def _describe(kind: Any, lo: float, hi: float, closed: bool) -> str:
    if isinstance(kind, tuple):
        return "one of " + ", ".join(repr(k) for k in kind)
    if kind == "bool":
        return "true or false"
    what = {"int": "an integer", "float": "a number", "float?": "a number or none",
            "point?": "three numbers [x, y, z] or none"}[kind]
    return f"{what} in {'[' if closed else '('}{lo:g}, {hi:g}]"


def check_fields(obj: object, fields: Mapping[str, Range], owner: str, *,
                 path: str | os.PathLike[str] | None = None) -> None:
    """Raise :class:`InputError` naming ``owner.field`` for the first field of ``obj``
    whose value has the wrong type or lies outside its range."""
    for name, (kind, lo, hi, closed) in fields.items():
        v = getattr(obj, name)
        if isinstance(kind, tuple):
            ok = isinstance(v, str) and v in kind
        elif kind == "bool":
            ok = isinstance(v, bool)
        elif kind == "int":
            ok = isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi
        elif kind == "point?":
            ok = v is None or (isinstance(v, tuple | list) and len(v) == 3
                               and all(_real(x) and lo <= x <= hi for x in v))
        else:
            ok = ((v is None and kind == "float?")
                  or (_real(v) and (lo <= v if closed else lo < v) and v <= hi))
        if not ok:
            shown = repr(v) if len(repr(v)) <= 60 else repr(v)[:57] + "..."
            raise InputError(f"{name} = {shown} is out of range.", path=path,
                             field=f"{owner}.{name}",
                             fix=f"give {_describe(kind, lo, hi, closed)} (see the {owner} "
                                 "docstring).")


def config_to_dict(config: PlanConfig) -> dict[str, Any]:
    """Every PlanConfig field, FitConfig's under ``"fit"`` (JSON- and TOML-ready)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        v = getattr(config, f.name)
        if f.name == "fit":
            v = {g.name: getattr(v, g.name) for g in dataclasses.fields(v)}
        elif isinstance(v, tuple):
            v = list(v)
        out[f.name] = v
    return out


def config_from_dict(data: Mapping[str, Any], *, path: str | os.PathLike[str] | None = None,
                     base: PlanConfig | None = None) -> PlanConfig:
    """A PlanConfig from :func:`config_to_dict`'s layout; fields not given keep ``base``'s
    values (default: PlanConfig's defaults). Unknown keys and bad values are errors."""
    from .fitting import FitConfig
    from .planner import PlanConfig

    cfg = base or PlanConfig()
    if not isinstance(data, Mapping):
        raise InputError(f"expected a table of settings, got {type(data).__name__}.",
                         path=path, fix="write key = value lines (see docs/reproducible.md).")
    unknown = sorted(set(data) - set(PLAN_FIELDS) - {"fit"})
    if unknown:
        raise InputError(f"unknown settings {unknown}.", path=path, field=unknown[0],
                         fix=f"use only PlanConfig fields: {', '.join(PLAN_FIELDS)}, and a "
                             "[fit] table.")
    fit_data = data.get("fit", {})
    if not isinstance(fit_data, Mapping):
        raise InputError("must be a table of FitConfig fields.", path=path, field="fit",
                         fix="write [fit] followed by key = value lines.")
    unknown = sorted(set(fit_data) - set(FIT_FIELDS))
    if unknown:
        raise InputError(f"unknown settings {unknown}.", path=path, field=f"fit.{unknown[0]}",
                         fix=f"use only FitConfig fields: {', '.join(FIT_FIELDS)}.")
    plain: dict[str, Any] = {
        k: (None if v == "none" and PLAN_FIELDS[k][0] in ("float?", "point?") else v)
        for k, v in data.items() if k != "fit"}
    if isinstance(plain.get("viewpoint"), list):
        plain["viewpoint"] = tuple(plain["viewpoint"])
    fit = dataclasses.replace(cfg.fit, **fit_data) if fit_data else cfg.fit
    new: PlanConfig = dataclasses.replace(cfg, fit=fit, **plain)
    check_fields(new, PLAN_FIELDS, "PlanConfig", path=path)
    check_fields(fit, FIT_FIELDS, "FitConfig", path=path)
    if not isinstance(fit, FitConfig) or not isinstance(new, PlanConfig):
        raise InputError("bad settings.", path=path)  # unreachable; for the type checker
    return new


def load_config(path: str | os.PathLike[str], *, base: PlanConfig | None = None) -> PlanConfig:
    """Read a settings file: TOML (see the module docstring), or a grasps file (JSON)
    whose recorded ``settings.plan`` are taken."""
    p = input_file(path, fix="give a settings .toml or a grasps .json file.",
                   max_bytes=MAX_TOML_BYTES)
    if p.suffix.lower() == ".json":
        from .io import read_grasps

        doc = read_grasps(p)
        plan = (doc.get("settings") or {}).get("plan") if isinstance(doc.get("settings"),
                                                                     dict) else None
        if plan is None:
            raise InputError("the grasps file records no settings (written by an older "
                             "isfgrasp).", path=p, field="settings.plan",
                             fix="re-plan with the options it was made with.")
        return config_from_dict(plan, path=p, base=base)
    try:
        data = tomllib.loads(Path(p).read_text(encoding="utf-8"))
    except RecursionError:
        raise InputError("the TOML is nested too deeply to be a settings file.", path=p,
                         fix="write key = value lines and one [fit] table.") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"malformed TOML: {exc}.", path=p,
                         fix="fix the TOML syntax there.") from None
    return config_from_dict(data, path=p, base=base)


def dumps_toml(config: PlanConfig) -> str:
    """The settings as a TOML file :func:`load_config` reads back to the same config."""
    d = config_to_dict(config)

    def val(v: Any) -> str:
        return json.dumps(v)  # JSON numbers, strings, lists are TOML too

    lines = [f"{k} = {val('none' if v is None else v)}" for k, v in d.items() if k != "fit"]
    lines += ["", "[fit]"] + [f"{k} = {val(v)}" for k, v in d["fit"].items()]
    return "\n".join(lines) + "\n"
