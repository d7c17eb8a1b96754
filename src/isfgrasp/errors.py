"""Exception family of isfgrasp.

Every error caused by user input derives from :class:`InputError` (a ``ValueError``) and
says which file, which field, what was found and how to fix it.
"""

from __future__ import annotations

from os import PathLike

__all__ = [
    "IsfgraspError",
    "InputError",
    "GripperFormatError",
    "ObjectFormatError",
    "GraspFileError",
    "MissingExtraError",
    "one_line",
]


def one_line(text: object) -> str:
    """``text`` with newlines and other control characters escaped, so that every error
    message is one line (a file name may hold a newline)."""
    s = str(text)
    if s.isprintable():
        return s
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in s)


class IsfgraspError(Exception):
    """Base class of every error raised on purpose by isfgrasp."""


class InputError(IsfgraspError, ValueError):
    """Bad user input.

    Parameters
    ----------
    message : str
        What is wrong, quoting the value received.
    path : path-like, optional
        The file the bad input came from.
    field : str, optional
        The key, element or column inside that file.
    fix : str, optional
        One sentence on how to fix it.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | PathLike[str] | None = None,
        field: str | None = None,
        fix: str | None = None,
    ) -> None:
        self.path = None if path is None else one_line(path)
        self.field = None if field is None else one_line(field)
        self.fix = None if fix is None else one_line(fix)
        self.message = one_line(message)
        message = self.message
        field = self.field
        fix = self.fix
        where = ": ".join(p for p in (self.path, field) if p)
        text = f"{where}: {message}" if where else message
        if fix:
            text = f"{text} Fix: {fix}"
        super().__init__(text)


class GripperFormatError(InputError):
    """A gripper description (URDF or ``*.gripper.toml``) is malformed."""


class ObjectFormatError(InputError):
    """An object mesh or point cloud cannot be used."""


class NoPartSeen(ObjectFormatError):
    """The views show no part above the table (an empty table, or a wrong camera pose)."""


class GraspFileError(InputError):
    """A grasps file is malformed or does not match the gripper/object given."""


class MissingExtraError(IsfgraspError, ImportError):
    """An optional dependency is missing; the message names the extra to install."""

    def __init__(self, extra: str, package: str) -> None:
        super().__init__(
            f"this feature needs the '{package}' package. "
            f"Fix: pip install 'isfgrasp[{extra}]'"
        )
