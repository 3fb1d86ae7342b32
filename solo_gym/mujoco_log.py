"""MuJoCo's warnings to Python logging, instead of stdout and a ``MUJOCO_LOG.TXT`` in the current directory.

MuJoCo's default warning handler prints each warning and appends it to ``MUJOCO_LOG.TXT`` in the
process's working directory (``mju_warning`` in MuJoCo's ``engine_util_errmem.c``). A simulation
going unstable warns that way (e.g. "Nan, Inf or huge value in QACC at DOF 0. The simulation is
unstable."), once per warning kind until the ``MjData`` is reset. MuJoCo's errors never reach
that file under the Python bindings: they raise ``mujoco.FatalError``.

:func:`route_mujoco_warnings` replaces the default handler, process-wide, by one that logs to the
``solo_gym.mujoco_log`` logger at level WARNING.
"""

from __future__ import annotations

import _thread
import logging

logger = logging.getLogger(__name__)


def _log_warning(message: str) -> None:
    """Log one MuJoCo warning (called by MuJoCo's C code)."""
    # An exception escaping into MuJoCo's C code aborts the process: let none out.
    try:
        logger.warning("MuJoCo warning: %s", message)
    except KeyboardInterrupt:  # Ctrl-C while logging: deliver it again once back in Python
        _thread.interrupt_main()
    except Exception:  # noqa: BLE001 - a broken log handler must not abort the simulation
        pass


def route_mujoco_warnings() -> bool:
    """Send MuJoCo's warnings to logging (logger ``solo_gym.mujoco_log``); return whether they go there.

    Idempotent. A warning handler installed by the user (``mujoco.set_mju_user_warning``) is
    kept: then nothing changes and the result is False.
    """
    import mujoco

    current = mujoco.get_mju_user_warning()
    if current is _log_warning:
        return True
    if current is not None:
        logger.debug("MuJoCo already has a warning handler (%r): left in place", current)
        return False
    mujoco.set_mju_user_warning(_log_warning)
    return True
