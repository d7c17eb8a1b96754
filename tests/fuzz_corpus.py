"""A seeded corpus of malformed inputs, one family per file format, and the public call that
reads each (shared by ``tests/test_fuzz.py`` and ``benchmarks/bench_fuzz.py``).

Each case starts from a valid file of its format (:func:`seed_files`) and applies one
mutation drawn with ``numpy.random.default_rng(seed)``: byte-level (truncate, flip, insert,
delete or duplicate lines, swap a number for NaN / 1e308 / -1 / a 30-digit integer, inflate
the counts of a header, deep nesting, control characters) or structural (a JSON / TOML /
URDF value replaced by one of another type or out of range, a key dropped or added).
:func:`run_library` passes a file to the public call of its format and returns the outcome:
``ok``, ``error`` (one of isfgrasp's own errors: the promise), or ``crash`` (anything else).
"""

from __future__ import annotations

import io
import json
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

FORMATS = ("mesh.stl", "mesh.obj", "mesh.ply", "mesh.off", "cloud.ply", "cloud.pcd",
           "cloud.xyz", "cloud.npy", "urdf", "gripper.toml", "grasps.json", "settings.toml")

URDF = """<?xml version="1.0"?>
<robot name="fuzzgrip">
  <link name="palm"><collision><origin xyz="0 0 -0.01" rpy="0 0 0"/>
    <geometry><box size="0.06 0.03 0.02"/></geometry></collision></link>
  <link name="left"><collision><origin xyz="0 0 0.03" rpy="0 0 0"/>
    <geometry><box size="0.004 0.01 0.02"/></geometry></collision></link>
  <link name="right"><collision><origin xyz="0 0 0.03" rpy="0 0 0"/>
    <geometry><box size="0.004 0.01 0.02"/></geometry></collision></link>
  <joint name="j" type="prismatic"><parent link="palm"/><child link="left"/>
    <origin xyz="-0.012 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.01" effort="1" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="palm"/><child link="right"/>
    <origin xyz="0.012 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.01" upper="0" effort="1" velocity="1"/>
    <mimic joint="j" multiplier="-1" offset="0"/></joint>
</robot>
"""

GRIPPER_TOML = """name = "fuzzgrip"
urdf = "fuzzgrip.urdf"
approach = [0.0, 0.0, 1.0]
initial = [0.005]

[[fingers]]
link = "left"
contact_faces = { normal = [1.0, 0.0, 0.0], max_angle_deg = 10.0 }

[[fingers]]
link = "right"
contact_faces = { normal = [-1.0, 0.0, 0.0], max_angle_deg = 10.0 }
"""

WEIRD_NUMBERS = [b"nan", b"inf", b"-inf", b"-1", b"0", b"1e308", b"-1e308", b"1e30",
                 b"1e-320", b"999999999999999999999999999999", b"", b"a", b"1,5", b"0x10",
                 b"1000000000", b"-0"]


def _weird_values(rng: np.random.Generator) -> Any:
    choices: list[Any] = [None, True, False, -1, 0, 10**30, 10**1000 if rng.random() < 0.1
                          else 2**63, -(2**63), 1e308, float("nan"), float("inf"), -1e-300,
                          "", "a\nb", "x" * 300, [], [1, 2], [[1, 2], [3]], {}, {"a": 1},
                          [float("nan")] * 3, "none", 0.5, 1e-9]
    return choices[int(rng.integers(len(choices)))]


def _box_mesh() -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(0.02, 0.02, 0.05))


def _grasps_doc() -> dict[str, Any]:
    from isfgrasp.planner import PlanConfig
    from isfgrasp.settings import config_to_dict

    pose = np.eye(4)
    pose[2, 3] = -0.04
    return {"format": "isfgrasp.grasps/1", "isfgrasp_version": "0.1.0",
            "object": {"path": "box.stl", "scale": 1.0, "frame": "object"},
            "gripper": {"name": "groove-r10", "path": None, "builtin": "groove-r10"},
            "config": {"samples": 2, "seed": 0},
            "settings": {"plan": config_to_dict(PlanConfig(samples=2)),
                         "output": {"include_colliding": False}},
            "timing": {}, "summary": {},
            "grasps": [{"rank": 1, "pose": pose.tolist(), "joints": {"finger_joint": 0.011},
                        "collision_free": True}]}


def seed_files() -> dict[str, bytes]:
    """A valid file of every format (the gripper's TOML refers to ``fuzzgrip.urdf``)."""
    from isfgrasp.planner import PlanConfig
    from isfgrasp.settings import dumps_toml

    box = _box_mesh()
    out: dict[str, bytes] = {}
    for fmt in ("stl", "obj", "ply", "off"):
        data = box.export(file_type=fmt)
        out[f"mesh.{fmt}"] = data if isinstance(data, bytes) else data.encode()
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.015)
    pts, nrm = sphere.vertices, sphere.vertex_normals
    rows = "\n".join(" ".join(f"{v:.6f}" for v in (*p, *n)) for p, n in zip(pts, nrm,
                                                                           strict=True))
    ply = (f"ply\nformat ascii 1.0\nelement vertex {len(pts)}\nproperty float x\n"
           "property float y\nproperty float z\nproperty float nx\nproperty float ny\n"
           "property float nz\nend_header\n") + rows + "\n"
    out["cloud.ply"] = ply.encode()
    pcd = ("VERSION .7\nFIELDS x y z normal_x normal_y normal_z\nSIZE 4 4 4 4 4 4\n"
           f"TYPE F F F F F F\nCOUNT 1 1 1 1 1 1\nWIDTH {len(pts)}\nHEIGHT 1\n"
           f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\nDATA ascii\n") + rows + "\n"
    out["cloud.pcd"] = pcd.encode()
    out["cloud.xyz"] = (rows + "\n").encode()
    buf = io.BytesIO()
    np.save(buf, np.hstack([pts, nrm]))
    out["cloud.npy"] = buf.getvalue()
    out["urdf"] = URDF.encode()
    out["gripper.toml"] = GRIPPER_TOML.encode()
    out["grasps.json"] = json.dumps(_grasps_doc(), indent=1).encode()
    out["settings.toml"] = dumps_toml(PlanConfig(samples=2)).encode()
    return out


# ------------------------------------------------------------------------------ mutations

_NUMBER = re.compile(rb"-?\d+(\.\d+)?([eE][-+]?\d+)?")


def _lines(data: bytes) -> list[bytes]:
    return data.split(b"\n")


def _byte_mutation(data: bytes, rng: np.random.Generator) -> bytes:
    kind = int(rng.integers(11))
    n = max(len(data), 1)
    if kind == 0:  # truncate
        return data[: int(rng.integers(n))]
    if kind == 1:  # flip bytes
        b = bytearray(data)
        for _ in range(int(rng.integers(1, 20))):
            if b:
                b[int(rng.integers(len(b)))] = int(rng.integers(256))
        return bytes(b)
    if kind == 2:  # insert random bytes
        i = int(rng.integers(n))
        return data[:i] + rng.bytes(int(rng.integers(1, 64))) + data[i:]
    if kind == 3:  # delete or duplicate lines
        lines = _lines(data)
        i = int(rng.integers(len(lines)))
        if rng.random() < 0.5:
            del lines[i]
        else:
            lines[i:i] = [lines[i]] * int(rng.integers(1, 1000))
        return b"\n".join(lines)
    if kind in (4, 5, 6):  # a number swapped for a weird one (more often near the header)
        matches = list(_NUMBER.finditer(data[: 2000 if kind == 4 else len(data)]))
        if not matches:
            return data + b" nan"
        m = matches[int(rng.integers(len(matches)))]
        new = WEIRD_NUMBERS[int(rng.integers(len(WEIRD_NUMBERS)))]
        return data[: m.start()] + new + data[m.end():]
    if kind == 7:  # inflate every count in the header
        head, sep, body = data.partition(b"end_header") if b"end_header" in data else (
            data[:300], b"", data[300:])
        big = [b"1000000000", b"4294967295", b"99999999999", b"-5"][int(rng.integers(4))]
        return re.sub(rb"\b\d+\b", big, head) + sep + body
    if kind == 8:  # deep nesting or a huge line
        depth = int(rng.choice([1000, 100_000]))
        return data[: n // 2] + b"[" * depth + b"]" * depth + data[n // 2:]
    if kind == 9:  # control characters and invalid UTF-8
        i = int(rng.integers(n))
        return data[:i] + b"\x00\xff\xfe\n\r\x1b[31m" + data[i:]
    return b""  # empty file


def _json_paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _json_paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:6]):
            out += _json_paths(v, (*prefix, i))
    return out


def _structural(doc: Any, rng: np.random.Generator) -> Any:
    """Replace, delete or add a value at a random place of a JSON-like document."""
    paths = [p for p in _json_paths(doc) if p]
    if not paths:
        return _weird_values(rng)
    path = paths[int(rng.integers(len(paths)))]
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    key = path[-1]
    r = rng.random()
    if r < 0.15 and isinstance(parent, dict):
        del parent[key]
    elif r < 0.25 and isinstance(parent, dict):
        parent[f"unknown_{int(rng.integers(100))}"] = _weird_values(rng)
    else:
        parent[key] = _weird_values(rng)
    return doc


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v == float("inf") else
                                     "-inf" if v == float("-inf") else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()
                               if x is not None) + "}"
    return '"none"'


def _dump_toml(doc: dict[str, Any]) -> bytes:
    """Inline TOML (every table inline) of a dict; None is written as the string "none"."""
    return "\n".join(f"{json.dumps(str(k))} = {_toml_value(v)}"
                     for k, v in doc.items()).encode()


def _urdf_structural(data: bytes, rng: np.random.Generator) -> bytes:
    root = ET.fromstring(data)
    elems = list(root.iter())
    e = elems[int(rng.integers(len(elems)))]
    r = rng.random()
    if r < 0.6 and e.attrib:
        key = list(e.attrib)[int(rng.integers(len(e.attrib)))]
        e.set(key, ["nan", "1e30", "-1", "", "a b c", "1e6 1e6 1e6", "0 0 0", "1e30 0 0",
                    "palm", "missing", "revolute", "0.5", "x\ny"][int(rng.integers(13))])
    elif r < 0.8:
        for parent in root.iter():
            if e in list(parent):
                parent.remove(e)
                break
    else:
        e.append(ET.fromstring('<geometry><sphere radius="1e6"/></geometry>'
                               if rng.random() < 0.5 else '<mimic joint="j2"/>'))
    return ET.tostring(root)


def mutate(fmt: str, data: bytes, rng: np.random.Generator) -> bytes:
    """One mutation of ``data`` (a valid file of format ``fmt``)."""
    if rng.random() < 0.5:
        if fmt == "grasps.json":
            return json.dumps(_structural(json.loads(data), rng)).encode()
        if fmt in ("gripper.toml", "settings.toml"):
            import tomllib

            return _dump_toml(_structural(tomllib.loads(data.decode()), rng))
        if fmt == "urdf":
            return _urdf_structural(data, rng)
    return _byte_mutation(data, rng)


def corpus(seed: int, per_format: int) -> list[tuple[str, bytes]]:
    """``per_format`` mutated files of every format, the same for the same seed."""
    seeds = seed_files()
    rng = np.random.default_rng(seed)
    return [(fmt, mutate(fmt, seeds[fmt], rng)) for _ in range(per_format) for fmt in FORMATS]


# ------------------------------------------------------------------------------ running

def suffix(fmt: str) -> str:
    return {"urdf": ".urdf", "gripper.toml": ".gripper.toml", "grasps.json": ".json",
            "settings.toml": ".toml"}.get(fmt, "." + fmt.split(".")[1])


def write_case(folder: Path, fmt: str, data: bytes, name: str = "case") -> Path:
    """Write a case into ``folder``; URDF cases come with the valid gripper TOML (returned)
    and gripper TOML cases with the valid URDF; grasps files with the box they name."""
    folder.mkdir(parents=True, exist_ok=True)
    seeds = seed_files() if fmt in ("urdf", "gripper.toml", "grasps.json") else {}
    if fmt == "urdf":
        (folder / "fuzzgrip.urdf").write_bytes(data)
        path = folder / f"{name}.gripper.toml"
        path.write_bytes(seeds["gripper.toml"])
        return path
    if fmt == "gripper.toml":
        (folder / "fuzzgrip.urdf").write_bytes(seeds["urdf"])
    if fmt == "grasps.json":
        (folder / "box.stl").write_bytes(seeds["mesh.stl"])
    path = folder / f"{name}{suffix(fmt)}"
    path.write_bytes(data)
    return path


def library_call(fmt: str, *, plan: bool = False) -> Callable[[Path], object]:
    """The public call that reads a file of ``fmt`` (with ``plan``: and plans on it)."""
    import isfgrasp as ig
    from isfgrasp.settings import load_config

    def objects(path: Path) -> object:
        obj = ig.load_object(path)
        if not plan:
            return ig.prepare_object(obj)
        gripper = ig.load_gripper(ig.builtin_gripper_path("groove-r10"))
        return ig.Planner(gripper, ig.PlanConfig(samples=2)).plan(obj)

    if fmt.startswith(("mesh", "cloud")):
        return objects
    if fmt in ("urdf", "gripper.toml"):
        return ig.load_gripper
    if fmt == "grasps.json":
        return ig.read_grasps
    return load_config


def run_library(fmt: str, path: Path, *, plan: bool = False) -> tuple[str, str]:
    """``(outcome, detail)``: ``("ok", "")``, ``("error", message)`` for isfgrasp's own
    errors, ``("crash", "Type: message")`` for anything else."""
    from isfgrasp.errors import IsfgraspError

    try:
        library_call(fmt, plan=plan)(path)
    except IsfgraspError as exc:
        return "error", str(exc)
    except Exception as exc:  # noqa: BLE001 - what the fuzz suite is looking for
        return "crash", f"{type(exc).__name__}: {str(exc)[:300]}"
    return "ok", ""
