"""Work started ahead, in a forked child process, while the parent goes on with something else.

A high-to-low texture bake unwraps its low-poly mesh (xatlas: 0.9 s on the 1.6M scan's 5,000-triangle
low-poly mesh) and loads its high-poly source (1.4 s); both hold the GIL, so threads would take turns.  A
forked child unwraps while the parent loads, on the other core, and sends back the result (a pickle
through a pipe): the 1.6M pair's uv stage 0.9 -> 0 s.

Only the command line's own process forks (``allow``, from ``budget.tune_command_line``: a library
caller's process is never forked), where ``os.fork`` exists, no other Python thread runs and numba's
threads have not started (a child forked beside running threads could find a lock held for good;
the BLAS worker threads numpy and scipy start at import are parked, and OpenBLAS re-arms them across a
fork with its own ``pthread_atfork`` handlers).
Anywhere else, and where the child dies, the work runs in the parent at ``result()``; what the work
raised in the child is raised there again.
"""

from __future__ import annotations

import os
import pickle
import threading
from typing import Callable

_ALLOWED = False


def allow() -> None:
    """Let this process fork for work ahead (the command line's own process)."""
    global _ALLOWED
    _ALLOWED = True


def can_fork() -> bool:
    from aobake.core import jit

    return _ALLOWED and hasattr(os, "fork") and threading.active_count() == 1 and not jit.started()


class Ahead:
    """``work(*args)`` started in a forked child where that is safe (``can_fork``), else at ``result()``."""

    def __init__(self, work: Callable, *args):
        self._work, self._args = work, args
        self._pid = self._pipe = None
        self.forked = False
        if not can_fork():
            return
        read, write = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: do the work, send the result or the error, leave without any teardown
            os.close(read)
            try:
                payload = pickle.dumps((True, work(*args)), pickle.HIGHEST_PROTOCOL)
            except BaseException as exc:  # noqa: BLE001  (sent back whole, raised in the parent)
                try:
                    payload = pickle.dumps((False, exc), pickle.HIGHEST_PROTOCOL)
                except Exception:  # noqa: BLE001
                    payload = b""
            with os.fdopen(write, "wb") as out:
                out.write(payload)
            os._exit(0)
        os.close(write)
        self._pid, self._pipe, self.forked = pid, read, True

    def result(self):
        """What the work returned (or raised)."""
        if self._pid is None:
            return self._work(*self._args)
        with os.fdopen(self._pipe, "rb") as inp:
            data = inp.read()  # (read to the end before waiting: the child may fill the pipe)
        os.waitpid(self._pid, 0)
        self._pid = None
        try:
            ok, value = pickle.loads(data)
        except Exception:  # noqa: BLE001  (the child died before it could answer: the work is done here)
            return self._work(*self._args)
        if ok:
            return value
        raise value

    def __del__(self):
        if self._pid is not None:  # never asked for: reap the child
            try:
                os.close(self._pipe)
                os.waitpid(self._pid, 0)
            except OSError:
                pass
