"""Keep pybullet's C-level chatter off the terminal.

pybullet prints its build stamp (``pybullet build time: …``) to fd 2 when it is imported and a
stray ``argv[0]=`` to fd 1 when a client connects. Both come from C ``printf`` calls that
Python's ``sys.stdout``/``sys.stderr`` never see, so the only way to hide them is to point the
OS-level descriptors elsewhere around those two calls; every pybullet import and connect in the
package goes through ``quiet_c_output``.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager


def _flush_c_stdio() -> None:
    """Flush C's stdio buffers, so what was printed inside lands in /dev/null, not later."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


@contextmanager
def quiet_c_output() -> Iterator[None]:
    """Send fds 1 and 2 to /dev/null for the duration (Python's own output is flushed first)."""
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            stream.flush()
    saved = [os.dup(fd) for fd in (1, 2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in (1, 2):
            os.dup2(devnull, fd)
        yield
    finally:
        _flush_c_stdio()
        for fd, copy in zip((1, 2), saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)
