"""Element counts of mesh files read from their headers, checked before a reader allocates.

A PLY or OFF header, or a binary STL's triangle count, can claim 10^9 elements in a file
of a few bytes; trimesh would then allocate for the claim (or loop over it). The counts are
checked against :data:`~isfgrasp.validate.MAX_POINTS` / :data:`~isfgrasp.validate.MAX_FACES`
and against what the file's size can hold.
"""

from __future__ import annotations

import re
from pathlib import Path

from .errors import InputError
from .validate import MAX_FACES, MAX_POINTS

__all__ = ["check_mesh_header"]

_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2,
              "int16": 2, "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4,
              "float": 4, "float32": 4, "double": 8, "float64": 8}


def _limit(name: str) -> int:
    return MAX_POINTS if name.startswith("vert") else MAX_FACES


def check_mesh_header(path: Path, *, error: type[InputError]) -> None:
    """Raise ``error`` when the header of the PLY, OFF or binary STL at ``path`` claims
    more elements than the limits allow or than the file's size can hold."""
    suffix = path.suffix.lower()
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(65536)
    if suffix == ".ply":
        _check_ply(head, size, path, error)
    elif suffix == ".off":
        _check_off(head, size, path, error)
    elif suffix == ".stl" and not head.lstrip()[:5].lower() == b"solid" and len(head) >= 84:
        n = int.from_bytes(head[80:84], "little")
        if n > MAX_FACES or 84 + 50 * n > size:
            raise error(f"the binary STL header claims {n} triangles but the file holds "
                        f"{max(size - 84, 0) // 50} (limit {MAX_FACES}, docs/limits.md).",
                        path=path, field="triangle count",
                        fix="the file is truncated or corrupt; export it again.")


def _too_many(what: str, n: int, room: int, path: Path, error: type[InputError],
              field: str) -> None:
    limit = _limit(what)
    if n > limit or n > room:
        raise error(f"the header claims {n} {what} but the file can hold at most "
                    f"{min(room, limit)} (limit {limit}, docs/limits.md).", path=path,
                    field=field, fix="the file is truncated or corrupt; export it again.")


def _check_ply(head: bytes, size: int, path: Path, error: type[InputError]) -> None:
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        return  # not a PLY header we can read: trimesh's own error follows
    lines = head[:end].decode("ascii", errors="replace").splitlines()
    binary = any(line.startswith("format binary") for line in lines)
    body = size - end
    elements: list[tuple[str, int, int]] = []  # name, count, least bytes per element
    for line in lines:
        words = line.split()
        if len(words) >= 3 and words[0] == "element":
            try:
                count = int(words[2])
            except ValueError:
                raise error(f"element {words[1]} has count {words[2]!r}.", path=path,
                            field=f"element {words[1]}", fix="write an integer count."
                            ) from None
            if count < 0:
                raise error(f"element {words[1]} has a negative count {count}.", path=path,
                            field=f"element {words[1]}", fix="write a count >= 0.")
            elements.append((words[1], count, 0))
        elif len(words) >= 2 and words[0] == "property" and elements:
            name, count, least = elements[-1]
            kind = words[2] if words[1] == "list" and len(words) > 2 else words[1]
            elements[-1] = (name, count, least + _PLY_SIZES.get(kind, 1))
    for name, count, least in elements:
        per = max(least, 1) if binary else 2  # ascii: at least a digit and a separator
        _too_many({"vertex": "vertices", "face": "faces"}.get(name, f"{name} elements"), count,
                  body // per, path, error, f"element {name}")


_OFF_COUNTS = re.compile(rb"^\s*(\d+)\s+(\d+)(\s+\d+)?", re.MULTILINE)


def _check_off(head: bytes, size: int, path: Path, error: type[InputError]) -> None:
    text = head.split(b"\n")
    i = 0
    while i < len(text) and (not text[i].strip() or text[i].lstrip().startswith(b"#")):
        i += 1
    if i < len(text) and text[i].strip().upper().startswith(b"OFF"):
        rest = text[i].strip()[3:]
        i += 1
        if not rest.strip():
            while i < len(text) and (not text[i].strip() or text[i].lstrip().startswith(b"#")):
                i += 1
            rest = text[i] if i < len(text) else b""
        m = _OFF_COUNTS.match(rest)
        if m:
            nv, nf = int(m.group(1)), int(m.group(2))
            _too_many("vertices", nv, size // 6, path, error, "vertex count")
            _too_many("faces", nf, size // 8, path, error, "face count")
