"""Zenoh's threads below the control loop: on a contended CPU the loop runs first.

Zenoh receives, routes and sends in threads of its own (Rust, no GIL). Under a command flood they
need CPU in proportion to the flood, and there are half a dozen of them: at the loop's priority
(or only a little below it, measured with nice +10: the fault campaign's flood still made 38–42
of 800 ticks late on a loaded host) together they outweigh the loop's thread whenever the CPU is
short (a busy Pi, a shared host). At the lowest priority they get what the loop leaves; a flood
then waits in Zenoh's queues instead of in front of a tick.

On Linux the nice value is per thread and a new thread inherits its creator's, so renicing the
threads a session open created covers the threads Zenoh starts later from them. Zenoh starts its
thread pools once per process, with the first session: in ``raptor run`` that is the link's; a
link opened after another session of the same process finds no new threads and changes
nothing. Raising a nice value needs no privilege. Elsewhere (no ``/proc/self/task``) this does
nothing.
"""

from __future__ import annotations

import logging
import os
import threading

log = logging.getLogger(__name__)

#: the nice value of Zenoh's threads: the lowest priority
ZENOH_NICE = 19


def thread_ids() -> set[int]:
    """The kernel ids of this process's threads (empty where ``/proc`` does not list them)."""
    try:
        return {int(t) for t in os.listdir("/proc/self/task")}
    except OSError:
        return set()


def lower_new_threads(before: set[int], nice: int = ZENOH_NICE) -> int:
    """Give ``nice`` to the threads that appeared since ``before`` and that Python did not start
    (a Python thread — an executor worker, the recorder — keeps its priority). Returns how many
    were reniced; a thread that ended meanwhile is skipped."""
    python = {t.native_id for t in threading.enumerate()}
    changed = 0
    for tid in sorted(thread_ids() - before - python):
        try:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
            changed += 1
        except OSError as exc:
            log.debug("thread %d not reniced: %r", tid, exc)
    return changed
