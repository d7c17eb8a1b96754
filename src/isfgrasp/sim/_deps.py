"""Import the optional simulation dependencies, or fail naming the ``sim`` extra."""

from __future__ import annotations

from types import ModuleType

from ..errors import MissingExtraError


def require_mujoco() -> ModuleType:
    """The ``mujoco`` module.

    Raises
    ------
    MissingExtraError
        If ``mujoco`` is not installed (``pip install 'isfgrasp[sim]'``).
    """
    try:
        import mujoco
    except ImportError as exc:
        raise MissingExtraError("sim", "mujoco") from exc
    return mujoco


def require_coacd() -> ModuleType:
    """The ``coacd`` module, with its logging turned down to errors.

    Raises
    ------
    MissingExtraError
        If ``coacd`` is not installed (``pip install 'isfgrasp[sim]'``).
    """
    try:
        import coacd
    except ImportError as exc:
        raise MissingExtraError("sim", "coacd") from exc
    coacd.set_log_level("error")
    return coacd
