"""Child processes that do not outlive the process that started them (no ROS imports)."""
from __future__ import annotations

import signal


def _load_prctl():
    try:
        import ctypes
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):         # not Linux: children may outlive a killed parent
        return None


_PRCTL = _load_prctl()
_PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """``preexec_fn`` for child nodes: SIGTERM them when the process that started them dies.

    The nodes run in their own sessions (so a terminal's Ctrl-C reaches only the parent, which
    stops them in order); without this a parent killed with SIGKILL would leave them running.
    """
    if _PRCTL is not None:
        _PRCTL(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
