"""Readers for point-cloud files: PCD, XYZ/TXT, NPY and face-less PLY.

Each reader returns ``(points, normals)`` in file units: ``points`` ``(n, 3)`` float64 and
``normals`` ``(n, 3)`` float64 or ``None`` when the file has none. Shape, finiteness and
normal length are checked by the caller (:func:`isfgrasp.objects.object_from_points`);
the readers only raise :class:`~isfgrasp.errors.ObjectFormatError` for what they alone
can see (a bad header, a truncated body, an unexpected column count).
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ObjectFormatError
from .validate import MAX_POINTS

Array = NDArray[np.float64]
Cloud = tuple[Array, Array | None]

_PCD_TYPES = {("F", 4), ("F", 8), ("I", 1), ("I", 2), ("I", 4), ("I", 8),
              ("U", 1), ("U", 2), ("U", 4), ("U", 8)}
_PCD_NORMALS = ("normal_x", "normal_y", "normal_z")
_PCD_MAX_COUNT = 4096  # elements per field (histogram descriptors have a few hundred)


@dataclass(frozen=True, eq=False)
class CloudFile:
    """A point cloud as stored: ``points`` ``(n, 3)`` (NaN rows kept, row-major for an
    organised cloud), ``normals`` or ``None``, ``shape`` ``(height, width)`` when the cloud
    is organised (``height > 1``) else ``None``, ``viewpoint`` the sensor pose in the
    points' frame (PCD ``VIEWPOINT tx ty tz qw qx qy qz`` as a 4x4) or ``None`` when the
    file gives none."""

    points: Array
    normals: Array | None
    shape: tuple[int, int] | None
    viewpoint: Array | None


def read_pcd(path: Path) -> Cloud:
    """Read a PCD file (``DATA ascii`` or ``DATA binary``); fields other than
    ``x y z normal_x normal_y normal_z`` are ignored."""
    cloud = read_pcd_file(path)
    return cloud.points, cloud.normals


def read_pcd_file(path: Path) -> CloudFile:
    """Read a PCD file with its ``WIDTH``/``HEIGHT`` and ``VIEWPOINT``."""
    raw = path.read_bytes()
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise ObjectFormatError("the header has no DATA line.", path=path, field="DATA",
                                    fix="write a PCD v0.7 header ending in 'DATA ascii' or "
                                        "'DATA binary'.")
        line = raw[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        header[key.upper()] = values
        if key.upper() == "DATA":
            break

    def need(key: str) -> list[str]:
        if key not in header:
            raise ObjectFormatError(f"the header has no {key} line.", path=path, field=key,
                                    fix="write a complete PCD v0.7 header.")
        return header[key]

    names = need("FIELDS")
    sizes, types = need("SIZE"), need("TYPE")
    counts = header.get("COUNT", ["1"] * len(names))
    if not len(names) == len(sizes) == len(types) == len(counts):
        raise ObjectFormatError(
            f"FIELDS, SIZE, TYPE and COUNT list {len(names)}, {len(sizes)}, {len(types)} and "
            f"{len(counts)} entries.", path=path, field="FIELDS",
            fix="give one SIZE, TYPE and COUNT per field.")
    try:
        n = int(header["POINTS"][0]) if "POINTS" in header else (
            int(need("WIDTH")[0]) * int(need("HEIGHT")[0]))
        size_list = [int(s) for s in sizes]
        count_list = [int(c) for c in counts]
    except (ValueError, IndexError) as exc:
        raise ObjectFormatError(f"POINTS, WIDTH, HEIGHT, SIZE or COUNT is not an integer "
                                f"({exc}).", path=path, field="POINTS",
                                fix="write integer counts in the header.") from exc
    if n < 0 or n > MAX_POINTS or any(not 1 <= c <= _PCD_MAX_COUNT for c in count_list):
        raise ObjectFormatError(
            f"the header claims {n} points with COUNT {' '.join(counts)}; the limits are "
            f"{MAX_POINTS} points (docs/limits.md) and COUNT 1-{_PCD_MAX_COUNT} per field.",
            path=path, field="POINTS" if not 0 <= n <= MAX_POINTS else "COUNT",
            fix="write the true counts in the header (COUNT 1 for x y z).")
    for name, t, s in zip(names, types, size_list, strict=True):
        if (t.upper(), s) not in _PCD_TYPES:
            raise ObjectFormatError(f"field {name!r} has TYPE {t} SIZE {s}, which PCD does "
                                    "not define.", path=path, field="TYPE",
                                    fix="use F 4/8, I or U 1/2/4/8.")
    for name in ("x", "y", "z"):
        if name not in names:
            raise ObjectFormatError(f"FIELDS is {' '.join(names)}, without {name!r}.",
                                    path=path, field="FIELDS",
                                    fix="a point cloud needs fields x y z.")
    has_normals = [c in names for c in _PCD_NORMALS]
    if any(has_normals) and not all(has_normals):
        raise ObjectFormatError(f"FIELDS is {' '.join(names)}: it has some but not all of "
                                "normal_x normal_y normal_z.", path=path, field="FIELDS",
                                fix="give all three normal fields or none.")
    wanted = ["x", "y", "z", *(_PCD_NORMALS if all(has_normals) else ())]

    mode = header["DATA"][0].lower() if header["DATA"] else ""
    if mode == "ascii":
        offsets = np.cumsum([0, *count_list])
        text = raw[pos:].decode("ascii", errors="replace")
        try:
            table = _loadtxt(text)
        except ValueError as exc:
            raise ObjectFormatError(f"the ascii data cannot be parsed ({exc}).", path=path,
                                    field="DATA", fix="write one point per line, numbers only."
                                    ) from exc
        if table.shape != (n, offsets[-1]) and not (n == 0 and table.size == 0):
            raise ObjectFormatError(f"POINTS says {n} points of {offsets[-1]} numbers but the "
                                    f"data has {table.shape[0]} lines of {table.shape[1]}.",
                                    path=path, field="DATA",
                                    fix="make POINTS, COUNT and the data agree.")
        cols = [table[:, offsets[names.index(w)]] if table.size else np.zeros(0) for w in wanted]
    elif mode == "binary":
        dtype = np.dtype([(f"f{i}", f"<{t.lower()}{s}", (c,) if c > 1 else ())
                          for i, (t, s, c) in enumerate(zip(types, size_list, count_list,
                                                            strict=True))])
        if len(raw) - pos < n * dtype.itemsize:
            raise ObjectFormatError(f"POINTS says {n} points of {dtype.itemsize} bytes but the "
                                    f"data has only {len(raw) - pos} bytes.", path=path,
                                    field="DATA", fix="the file is truncated; write it again.")
        rec = np.frombuffer(raw, dtype=dtype, count=n, offset=pos)
        cols = [_first_column(rec[f"f{names.index(w)}"]) for w in wanted]
    elif mode == "binary_compressed":
        raise ObjectFormatError(
            "DATA binary_compressed is not supported.", path=path, field="DATA",
            fix="convert it, e.g. `pcl_convert_pcd_ascii_binary in.pcd out.pcd 1` (binary) or "
                "Open3D write_point_cloud(..., compressed=False).")
    else:
        raise ObjectFormatError(f"DATA is {' '.join(header['DATA'])!r}.", path=path,
                                field="DATA", fix="use 'DATA ascii' or 'DATA binary'.")
    data = np.column_stack(cols).astype(np.float64) if n else np.zeros((0, len(wanted)))
    shape = None
    if "WIDTH" in header and "HEIGHT" in header:
        try:
            width, height = int(header["WIDTH"][0]), int(header["HEIGHT"][0])
        except (ValueError, IndexError) as exc:
            raise ObjectFormatError(f"WIDTH {header['WIDTH']} or HEIGHT {header['HEIGHT']} "
                                    "is not an integer.", path=path, field="WIDTH",
                                    fix="write integer WIDTH and HEIGHT.") from exc
        if height > 1:
            if width * height != n:
                raise ObjectFormatError(
                    f"WIDTH x HEIGHT = {width} x {height} = {width * height} but POINTS is "
                    f"{n}.", path=path, field="HEIGHT",
                    fix="an organised cloud has WIDTH * HEIGHT points; an unorganised one "
                        "HEIGHT 1.")
            shape = (height, width)
    viewpoint = (parse_viewpoint(header["VIEWPOINT"], path, "VIEWPOINT")
                 if "VIEWPOINT" in header else None)
    return CloudFile(data[:, :3], data[:, 3:6] if len(wanted) == 6 else None, shape, viewpoint)


def parse_viewpoint(values: list[str], path: Path, field: str) -> Array:
    """The 4x4 pose of PCD ``VIEWPOINT tx ty tz qw qx qy qz`` values."""
    fix = ("write VIEWPOINT tx ty tz qw qx qy qz (translation, then a unit quaternion "
           "w first), e.g. 'VIEWPOINT 0 0 0 1 0 0 0'.")
    try:
        v = np.array([float(x) for x in values], dtype=np.float64)
    except ValueError as exc:
        raise ObjectFormatError(f"{' '.join(values)!r} are not numbers.", path=path,
                                field=field, fix=fix) from exc
    if v.shape != (7,) or not np.isfinite(v).all():
        raise ObjectFormatError(f"{' '.join(values)!r} is not 7 finite numbers.", path=path,
                                field=field, fix=fix)
    q = v[3:]
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > 1e-3:
        raise ObjectFormatError(f"the quaternion {q.tolist()} has length {norm:.6g}, not 1.",
                                path=path, field=field, fix=fix)
    w, x, y, z = q / norm
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    T[:3, 3] = v[:3]
    return T


def ply_header_comments(path: Path) -> list[list[str]]:
    """The words of the ``comment`` lines of a PLY header (the header only is read)."""
    out: list[list[str]] = []
    with path.open("rb") as fh:
        for _ in range(10_000):
            line = fh.readline()
            if not line:
                break
            words = line.decode("ascii", errors="replace").split()
            if words[:1] == ["end_header"]:
                break
            if words[:1] == ["comment"]:
                out.append(words[1:])
    return out


def _loadtxt(text: str) -> Array:
    """Numbers of ``text`` as a 2-D table; ``#`` starts a comment; no lines -> ``(0, 0)``."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Ee]mpty input.*|.*no data.*")
        table = np.loadtxt(io.StringIO(text), dtype=np.float64, ndmin=2, comments="#")
    return table


def _first_column(a: NDArray[Any]) -> NDArray[Any]:
    return a if a.ndim == 1 else a[:, 0]


def read_xyz(path: Path) -> Cloud:
    """Read whitespace- (or comma-) separated columns ``x y z [nx ny nz]``; ``#`` starts
    a comment."""
    text = path.read_text(errors="replace").replace(",", " ")
    try:
        table = _loadtxt(text)
    except ValueError as exc:
        raise ObjectFormatError(f"the columns cannot be parsed ({exc}).", path=path,
                                field="columns", fix="write one point per line: x y z "
                                "[nx ny nz], numbers only.") from exc
    return _split_columns(table, path)


def read_npy(path: Path) -> Cloud:
    """Read an ``(n, 3)`` (points) or ``(n, 6)`` (points and normals) ``.npy`` array.

    The header is checked first (a numeric 2-D array of at most ``MAX_POINTS`` rows that
    the file's size can hold), so a header that lies allocates nothing.
    """
    fix = "save it with numpy.save(path, array) with a numeric (n, 3) or (n, 6) array."
    try:
        with open(path, "rb") as fh:
            magic = fh.read(6)
            if magic[:2] == b"PK":
                raise ObjectFormatError("this is an .npz archive, not an .npy array.",
                                        path=path, fix="save one array with numpy.save, or "
                                        "extract it: numpy.load(path)['name'].")
            if magic != b"\x93NUMPY":
                raise ObjectFormatError("not an .npy file (no NUMPY magic).", path=path,
                                        fix=fix)
            fh.seek(0)
            version = np.lib.format.read_magic(fh)
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)
            shape, _, dtype = read_header(fh)
            body = path.stat().st_size - fh.tell()
    except ObjectFormatError:
        raise
    except (ValueError, OSError, EOFError, SyntaxError, TypeError) as exc:
        raise ObjectFormatError(f"not a readable .npy header ({exc}).", path=path,
                                fix=fix) from None
    if (not np.issubdtype(dtype, np.number) or np.issubdtype(dtype, np.complexfloating)
            or len(shape) != 2 or shape[1] not in (3, 6)):
        raise ObjectFormatError(f"the array has dtype {dtype} and shape {shape}.",
                                path=path, field="array",
                                fix="save a numeric (n, 3) or (n, 6) array.")
    if shape[0] > MAX_POINTS or shape[0] * shape[1] * dtype.itemsize > body:
        raise ObjectFormatError(f"the header claims a {shape} array; the file holds "
                                f"{body} bytes of data (limit {MAX_POINTS} points, "
                                "docs/limits.md).", path=path, field="array",
                                fix="the file is truncated or too large; save it again.")
    try:
        table = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise ObjectFormatError(f"not a readable .npy array ({exc}).", path=path,
                                fix="save it with numpy.save(path, array) with a numeric "
                                    "(n, 3) or (n, 6) array.") from exc
    if not np.issubdtype(table.dtype, np.number) or table.ndim != 2:
        raise ObjectFormatError(f"the array has dtype {table.dtype} and shape {table.shape}.",
                                path=path, field="array",
                                fix="save a numeric (n, 3) or (n, 6) array.")
    return _split_columns(table.astype(np.float64), path)


def _split_columns(table: Array, path: Path) -> Cloud:
    if table.size == 0:
        return np.zeros((0, 3)), None
    if table.shape[1] not in (3, 6):
        raise ObjectFormatError(f"found {table.shape[1]} columns.", path=path, field="columns",
                                fix="give 3 columns (x y z) or 6 (x y z nx ny nz); drop "
                                    "colours and other columns.")
    if table.shape[1] == 3:
        return table, None
    normals = table[:, 3:]
    length = float(np.median(np.linalg.norm(normals, axis=1)))
    if not 0.5 <= length <= 2.0:
        raise ObjectFormatError(f"columns 4-6 have median length {length:.3g}, so they are "
                                "not normals (colours?).", path=path, field="columns 4-6",
                                fix="keep only x y z, or x y z nx ny nz with unit normals.")
    return table[:, :3], normals


def cloud_from_ply_raw(raw: dict[str, Any], path: Path) -> Cloud:
    """Points and normals of the ``vertex`` element of a PLY as parsed by trimesh
    (``metadata['_ply_raw']``; ascii files give a dict of ``(n, 1)`` arrays, binary files
    a structured array)."""
    vertex = raw.get("vertex")
    if vertex is None:
        raise ObjectFormatError("the file has no 'vertex' element.", path=path,
                                field="vertex", fix="write the points as element vertex.")
    props = list(vertex.get("properties", {}).keys())
    if "data" not in vertex or int(vertex.get("length", 1) or 0) == 0:
        return np.zeros((0, 3)), None
    data = vertex["data"]
    for name in ("x", "y", "z"):
        if name not in props:
            raise ObjectFormatError(f"the vertex properties are {' '.join(props)}, without "
                                    f"{name!r}.", path=path, field="vertex",
                                    fix="a point cloud needs vertex properties x y z.")

    def column(name: str) -> Array:
        try:
            return np.asarray(data[name], dtype=np.float64).reshape(-1)
        except (TypeError, ValueError, KeyError, IndexError) as exc:
            raise ObjectFormatError(f"vertex property {name!r} cannot be read as numbers "
                                    f"({exc}).", path=path, field="vertex",
                                    fix="write one number per property and vertex.") from None

    xyz = [column(c) for c in ("x", "y", "z")]
    if len({len(c) for c in xyz}) != 1:
        raise ObjectFormatError("the vertex properties x, y, z have different lengths.",
                                path=path, field="vertex", fix="the file is corrupt; save "
                                "it again.")
    points = np.column_stack(xyz)
    for names in (("nx", "ny", "nz"), _PCD_NORMALS):
        present = [c in props for c in names]
        if all(present):
            nrm = [column(c) for c in names]
            if any(len(c) != len(points) for c in nrm):
                raise ObjectFormatError("the normals and points have different lengths.",
                                        path=path, field="vertex",
                                        fix="the file is corrupt; save it again.")
            return points, np.column_stack(nrm)
        if any(present):
            raise ObjectFormatError(f"the vertex properties are {' '.join(props)}: some but "
                                    f"not all of {' '.join(names)}.", path=path,
                                    field="vertex", fix="give all three normal properties "
                                    "or none.")
    return points, None
