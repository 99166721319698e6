"""Zenoh's threads below the control loop: on a contended CPU the loop runs first.

Zenoh receives, routes and sends in threads of its own (Rust, no GIL). Under a command flood they
need CPU in proportion to the flood — 1000 queries/s cost them about a tenth of a core — and at
the same priority as the control loop they take it from the loop whenever the CPU is short (a
busy Pi, a shared host). Niced, they get what the loop leaves; a flood then waits in Zenoh's
queues instead of in front of a tick.

On Linux the nice value is per thread and a new thread inherits its creator's, so renicing the
threads a session open created covers the threads Zenoh starts later from them. Raising a nice
value needs no privilege. Elsewhere (no ``/proc/self/task``) this does nothing.
"""

from __future__ import annotations

import logging
import os
import threading

log = logging.getLogger(__name__)

#: how much nicer than the thread that opens the session Zenoh's threads run
ZENOH_NICE = 10


def thread_ids() -> set[int]:
    """The kernel ids of this process's threads (empty where ``/proc`` does not list them)."""
    try:
        return {int(t) for t in os.listdir("/proc/self/task")}
    except OSError:
        return set()


def lower_new_threads(before: set[int], by: int = ZENOH_NICE) -> int:
    """Renice by ``by`` the threads that appeared since ``before`` and that Python did not start
    (a Python thread — an executor worker, the recorder — keeps its priority). Returns how many
    were reniced; a thread that ended meanwhile is skipped."""
    python = {t.native_id for t in threading.enumerate()}
    try:
        nice = min(19, os.getpriority(os.PRIO_PROCESS, 0) + by)
    except OSError:
        return 0
    changed = 0
    for tid in sorted(thread_ids() - before - python):
        try:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
            changed += 1
        except OSError as exc:
            log.debug("thread %d not reniced: %r", tid, exc)
    return changed
