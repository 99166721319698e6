"""Start Raptor's processes the way the real system runs them, and always clean up.

``raptor demo`` and the fault campaign run the router, the planner service, the simulator and
``raptor run`` as separate processes. :class:`ProcessGroup` starts each one (``python -m raptor
…`` with this interpreter), sends its output to ``<log_dir>/<name>.log``, can wait for a line it
prints (the simulator's ``ready``), and on exit stops every process it started — SIGTERM first
(so the runtime stops its motors and exits 0), SIGKILL after a grace period — even when the
caller fails or is interrupted.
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
                                text=True)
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
        """SIGTERM, then SIGKILL after ``grace_s``; returns the exit code."""
        child = self.children.pop(name, None)
        if child is None:
            return None
        proc = child.proc
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()
        return proc.returncode

    def stop_all(self) -> None:
        for name in reversed(list(self.children)):
            self.stop(name)

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()
