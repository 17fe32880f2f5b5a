"""Child processes that end with their parent, however the parent ends.

A parent stopped by SIGKILL (or a SIGTERM it does not handle) runs no clean-up, so its children
would go on as orphans: co-simulation nodes holding ports, pool workers using every core. On
Linux the kernel can send the child SIGTERM when its parent dies (prctl PR_SET_PDEATHSIG).
"""

from __future__ import annotations

import ctypes
import signal
import sys

_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent() -> bool:
    """Ask for SIGTERM when the parent dies; False where that is not available (non-Linux).

    The request covers only a parent that dies from now on: a caller that knows its parent's
    pid should check ``os.getppid()`` afterwards.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False
