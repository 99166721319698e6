"""Start Raptor's processes the way the real system runs them, and always clean up.

``raptor demo`` and the fault campaign run the router, the planner service, the simulator and
``raptor run`` as separate processes. :class:`ProcessGroup` starts each one (``python -m raptor
…`` with this interpreter), sends its output to ``<log_dir>/<name>.log``, can wait for a line it
prints (the simulator's ``ready``), and on exit stops every process it started — SIGTERM first
(so the runtime stops its motors and exits 0), SIGKILL after a grace period — even when the
caller fails or is interrupted.

Each child runs in a session (and process group) of its own, and is stopped as a group: the
planner service's worker processes go with it (they were left running when only the service
was signalled), and a Ctrl-C at the terminal reaches only the supervising command, which then
stops its children in order instead of having them all interrupted at once.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from raptor.errors import RaptorError


class ProcessError(RaptorError):
    """A child process failed to start, died early or did not say what was awaited."""


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log_path: Path

    def tail(self, n: int = 15) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ProcessGroup:
    def __init__(self, log_dir: Path, env: dict[str, str] | None = None) -> None:
        self.log_dir = log_dir
        self.children: dict[str, Child] = {}
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}

    def start(self, name: str, *args: str, stdout_pipe: bool = False) -> Child:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{name}.log"
        log = log_path.open("w")
        cmd = [sys.executable, "-m", "raptor", *args]
        log.write("$ " + " ".join(cmd) + "\n")
        log.flush()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE if stdout_pipe else log,
                                stderr=log, stdin=subprocess.DEVNULL, env=self.env,
                                text=True, start_new_session=True)
        log.close()
        child = Child(name, proc, log_path)
        self.children[name] = child
        return child

    def wait_line(self, child: Child, word: str, timeout_s: float) -> dict[str, str]:
        """Read ``child``'s stdout until a line starting with (or, for a phrase with a space,
        containing) ``word``; return every ``key value`` line seen. Copies the lines to its
        log."""
        seen: dict[str, str] = {}
        deadline = time.monotonic() + timeout_s
        assert child.proc.stdout is not None
        with child.log_path.open("a") as log:
            while time.monotonic() < deadline:
                line = child.proc.stdout.readline()
                if not line:
                    raise ProcessError(f"{child.name} exited before '{word}' "
                                       f"(code {child.proc.poll()}):\n{child.tail()}")
                log.write(line)
                key, _, value = line.strip().partition(" ")
                seen[key] = value
                if key == word or (" " in word and word in line):
                    return seen
        raise ProcessError(f"{child.name} did not print '{word}' within {timeout_s} s")

    def check_alive(self) -> None:
        for child in self.children.values():
            code = child.proc.poll()
            if code is not None:
                raise ProcessError(f"{child.name} exited with code {code}:\n{child.tail()}")

    def stop(self, name: str, grace_s: float = 5.0) -> int | None:
        """SIGTERM to the child's process group, SIGKILL after ``grace_s``; returns the
        child's exit code."""
        child = self.children.pop(name, None)
        if child is None:
            return None
        _signal_group(child.proc, signal.SIGTERM)
        return _reap(child, time.monotonic() + grace_s)

    def stop_all(self, grace_s: float = 2.0) -> None:
        """Every child at once (latest first), with one shared grace period."""
        children = [self.children.pop(n) for n in reversed(list(self.children))]
        for child in children:
            _signal_group(child.proc, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for child in children:
            _reap(child, deadline)

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


def _signal_group(proc: subprocess.Popen, sig: signal.Signals) -> None:
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _reap(child: Child, deadline: float) -> int | None:
    """Wait for the child until ``deadline``, then SIGKILL its group; whatever is left of
    the group (workers of a child that exited) is killed too."""
    proc = child.proc
    try:
        proc.wait(max(0.0, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        _signal_group(proc, signal.SIGKILL)
        proc.wait()
    _signal_group(proc, signal.SIGKILL)
    if proc.stdout is not None:
        proc.stdout.close()
    return proc.returncode
