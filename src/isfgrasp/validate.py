"""Checks at the boundary: input files, output paths and the documented size limits.

Every public entry point that takes a file or a size goes through these helpers, so bad
input is refused with one of the package's own errors (:mod:`isfgrasp.errors`) before any
large allocation. The limits are documented in ``docs/limits.md``; each is far above what
a grasp-planning input needs and far below what would exhaust a workstation.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from .errors import InputError, one_line

__all__ = [
    "MAX_FILE_BYTES", "MAX_GRASPS_BYTES", "MAX_TOML_BYTES", "MAX_POINTS", "MAX_FACES",
    "MAX_COORDINATE_M", "MAX_OBJECT_EXTENT_M", "MAX_GRIPPER_EXTENT_M", "MAX_PATCH_SAMPLES",
    "MAX_PLAN_SAMPLES", "CAMERA_RANGE_M",
    "MAX_URDF_NUMBER", "one_line", "is_file", "input_file", "output_path", "check_outputs",
]

MAX_FILE_BYTES = 2 * 1024**3  # any single input file
MAX_GRASPS_BYTES = 256 * 1024**2  # a grasps file (JSON)
MAX_TOML_BYTES = 16 * 1024**2  # a gripper or settings TOML, a URDF
MAX_POINTS = 20_000_000  # points of a cloud, vertices of a mesh
MAX_FACES = 20_000_000  # triangles of a mesh
MAX_COORDINATE_M = 1e6  # |coordinate| after scaling, metres
MAX_OBJECT_EXTENT_M = 5.0  # largest side of the object's bounding box, metres
MAX_GRIPPER_EXTENT_M = 2.0  # largest side of any gripper link's geometry, metres
MAX_PATCH_SAMPLES = 1_000_000  # contact-patch samples of one finger
MAX_PLAN_SAMPLES = 100_000  # PlanConfig.samples
CAMERA_RANGE_M = (0.01, 20.0)  # median distance of a camera view's points from its camera
MAX_URDF_NUMBER = 1e6  # |number| in a URDF attribute


def _stat(path: Path, error: type[InputError], fix: str,
          field: str | None = None) -> os.stat_result | None:
    try:
        return path.stat()
    except FileNotFoundError:
        return None
    except OSError as exc:
        why = {errno.ENAMETOOLONG: "the path or a file name in it is too long",
               errno.ELOOP: "it is a symbolic link loop",
               errno.EACCES: "permission denied",
               errno.ENOTDIR: "a part of the path is a file, not a folder"}.get(
                   exc.errno or 0, exc.strerror or type(exc).__name__)
        raise error(f"cannot open the file: {why}.", path=path, field=field, fix=fix) from None


def is_file(path: str | os.PathLike[str]) -> bool:
    """``Path.is_file`` that answers False instead of raising (name too long, loops)."""
    try:
        return Path(path).is_file()
    except (OSError, ValueError):
        return False


def input_file(path: str | os.PathLike[str], *, error: type[InputError] = InputError,
               fix: str = "check the path.", max_bytes: int = MAX_FILE_BYTES) -> Path:
    """Check that ``path`` is a readable regular file of at most ``max_bytes``.

    Raises ``error`` (an :class:`InputError` subclass) naming the path: missing, a folder,
    not a regular file, a symbolic-link loop, a name too long, unreadable, too large.
    """
    p = Path(path)
    if not str(path):
        raise error("the path is empty.", fix=fix)
    st = _stat(p, error, fix)
    if st is None:
        raise error("the file does not exist.", path=p, fix=fix)
    if stat.S_ISDIR(st.st_mode):
        raise error("this is a directory, not a file.", path=p, fix=fix)
    if not stat.S_ISREG(st.st_mode):
        raise error("this is not a regular file (a device, pipe or socket).", path=p, fix=fix)
    if st.st_size > max_bytes:
        raise error(f"the file is {st.st_size / 1024**2:.0f} MiB, over the limit of "
                    f"{max_bytes / 1024**2:.0f} MiB (docs/limits.md).", path=p, fix=fix)
    if not os.access(p, os.R_OK):
        raise error("the file is not readable (permission denied).", path=p,
                    fix="make it readable (chmod u+r) or copy it elsewhere.")
    try:
        with open(p, "rb"):
            pass
    except OSError as exc:
        raise error(f"cannot open the file ({exc.strerror or exc}).", path=p, fix=fix) from None
    return p


def output_path(path: str | os.PathLike[str] | None, *, field: str) -> Path:
    """Check, before any work, that a file can be written at ``path``.

    The path must not be empty, a folder, under a regular file, in a read-only or missing
    place that cannot be created, or in a pseudo file system (/proc, /sys, /dev). Nothing
    is created. Raises :class:`InputError` naming ``field`` (e.g. ``-o``).
    """
    if path is None or not str(path).strip():
        raise InputError("the output path is empty.", field=field,
                         fix="give a file name, e.g. grasps.json.")
    p = Path(path)
    fix = "choose another output file."
    st = _stat(p, InputError, fix, field)
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise InputError("this is a directory, not a file.", path=p, field=field,
                             fix=f"give a file name inside it, e.g. {p / 'out'}.")
        if not stat.S_ISREG(st.st_mode):
            raise InputError("this is not a regular file.", path=p, field=field, fix=fix)
    resolved = p.absolute()
    if resolved.parts[1:2] and resolved.parts[1] in ("proc", "sys", "dev"):
        raise InputError(f"/{resolved.parts[1]} is not a place for output files.", path=p,
                         field=field, fix=fix)
    # the nearest existing ancestor must be a folder we may write into
    parent = resolved.parent
    while True:
        pst = _stat(parent, InputError, fix, field)
        if pst is not None:
            break
        if parent.parent == parent:
            raise InputError("no part of the output path exists.", path=p, field=field,
                             fix=fix)
        parent = parent.parent
    if not stat.S_ISDIR(pst.st_mode):
        raise InputError(f"{parent} is a file, so nothing can be written under it.", path=p,
                         field=field, fix=fix)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"the folder {parent} is not writable.", path=p, field=field,
                         fix=fix)
    if st is not None and not os.access(p, os.W_OK):
        raise InputError("the file exists and is read-only.", path=p, field=field, fix=fix)
    return p


def check_outputs(**paths: str | os.PathLike[str] | None) -> None:
    """:func:`output_path` for every non-None ``field=path``; two fields naming the same
    file are an error too (``check_outputs(**{"-o": out, "--image": png})``), and so is an
    ``--image`` whose name does not end in ``.png`` (the pictures are PNG)."""
    seen: dict[Path, str] = {}
    for field, path in paths.items():
        if path is None:
            continue
        p = output_path(path, field=field).absolute()
        if field == "--image" and p.suffix.lower() != ".png":
            kind = p.suffix or "a file with no extension"
            raise InputError(f"the picture is written as PNG, not as {kind}.", path=p,
                             field=field, fix=f"name it {p.with_suffix('.png').name}.")
        if p in seen:
            raise InputError(f"{seen[p]} and {field} name the same file.", path=p, field=field,
                             fix="give them different file names.")
        seen[p] = field
