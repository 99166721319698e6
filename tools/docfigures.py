"""The figures README.md and docs/ quote, each with the command that produces it: checked, re-run.

Every figure registered in :data:`FIGURES` names the file that quotes it, the text quoted, the
command (as the doc writes it), how to read the figure from the command's output, and what the
command costs. Two modes:

* ``--check`` (cheap, CI; runs nothing): every registered figure is still quoted in its file,
  with its command and a date (``YYYY-MM-DD``) next to it — in the same paragraph, or in the
  text just above a table or code block (:data:`WINDOW_ABOVE` lines up to a heading).
* ``--run`` (default): re-runs the commands whose cost is at most ``--max-seconds`` (default 60;
  ``--only NAME`` picks figures, whatever their cost), reads each figure from the output and
  reports those the docs quote differently: ``stale README.md:65 paper-true-coverage: quotes
  '75.24 %', `raptor plan ...` now gives '75.31 %'``. With ``--update`` it also writes the new
  figure and today's date into the doc (the date nearest above the figure in its window) and
  the new figure into its :class:`Figure` here.

Exit status: 0 all fresh (or, with ``--check``, all in place), 1 stale or misplaced figures,
2 usage error. Commands run with this checkout first on ``PYTHONPATH``, at ``nice 10``, in the
repository (``cwd="repo"``) or in a scratch folder (``cwd="tmp"``, for commands that write
``plan.json``, ``out/`` ...). Adding a figure to a doc: quote it with its command and date, and
add a :class:`Figure` here; ``tests/test_docfigures.py`` runs ``--check``.

    python -m tools.docfigures --check
    python -m tools.docfigures                      # the cheap ones (≤ 60 s each)
    python -m tools.docfigures --max-seconds 600    # also the plans and the demo
    python -m tools.docfigures --only demo-under-load
"""

from __future__ import annotations

import argparse
import datetime
import os
import re
import shlex
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATE = re.compile(r"\b20\d\d-\d\d-\d\d\b")
#: how far above a figure its command and date may stand (a table's or code block's intro)
WINDOW_ABOVE = 16
WINDOW_BELOW = 3


@dataclass(frozen=True)
class Figure:
    """A figure quoted in ``doc`` as ``quoted``, produced by ``command`` (as the doc writes it).

    ``pattern`` is a regular expression on the command's stdout + stderr whose groups make the
    figure; ``fmt`` turns them into the quoted text (``{}`` as is; ``{:.2f} m`` reads them as
    floats). ``cost_s``: about how long the command takes on this machine."""

    name: str
    doc: str
    quoted: str
    command: str
    pattern: str
    fmt: str = "{}"
    cost_s: float = 10.0
    cwd: str = "repo"

    def render(self, groups: tuple[str, ...]) -> str:
        if re.search(r"\{:[^}]*[fge%]\}", self.fmt):
            return self.fmt.format(*map(float, groups))
        return self.fmt.format(*groups)


PAPER = "raptor plan --bed 4x2 --model paper --design -0.1499,-0.0999,0.0002,0.685 --evaluate"
FIGURES: tuple[Figure, ...] = (
    Figure("paper-true-coverage", "README.md", "75.24 %", PAPER,
           r"true coverage: (\d+\.\d+) %", "{} %", cost_s=5),
    Figure("coverage-paper-true", "docs/coverage.md", "75.24 %", PAPER,
           r"true coverage: (\d+\.\d+) %", "{} %", cost_s=5),
    Figure("coverage-paper-driven", "docs/coverage.md", "13.00 m", PAPER,
           r"driven path \(return rows inside the bed\): (\d+\.\d+) m", "{:.2f} m", cost_s=5),
    Figure("coverage-paper-jitter", "docs/coverage.md", "mean 74.95 %, worst 73.41 %", PAPER,
           r"mean (\d+\.\d+) %, 5th percentile [\d.]+ %, worst (\d+\.\d+) %",
           "mean {} %, worst {} %", cost_s=5),
    Figure("replay-fixture-ticks", "docs/capture.md", "1379 ticks, 275 poses",
           "raptor replay tests/captures/mission-2x2.mcap",
           r"reproduced: every tx byte, (\d+ ticks, \d+ poses)", cost_s=20),
    Figure("readme-default-plan", "README.md", "13.95 m",
           "raptor plan --bed 4x2 --evaluate --out plan.json --plots out/",
           r"(?m)^path: (\d+\.\d+) m", "{:.2f} m", cost_s=400, cwd="tmp"),
    Figure("max-path-least", "docs/planner.md", "13.560 m", "raptor plan --max-path 1",
           r"the least is (\d+\.\d+ m)", cost_s=400, cwd="tmp"),
    Figure("readme-demo-coverage", "README.md", "99.59 %", "raptor demo",
           r"true coverage, executed \[%\]\s+(\d+\.\d+)", "{} %", cost_s=400, cwd="tmp"),
    Figure("demo-under-load", "README.md", "10 of 10 runs done",
           "python -m tools.demo_under_load --runs 10", r"(\d+ of \d+ runs done)",
           cost_s=2500, cwd="tmp"),
    Figure("console-demo-under-load", "docs/console.md", "10 of 10 runs done",
           "python -m tools.demo_under_load --runs 10", r"(\d+ of \d+ runs done)",
           cost_s=2500, cwd="tmp"),
    Figure("faults-short", "docs/faults.md", "22/22 passed", "tools/faults/run --short",
           r"(\d+/\d+ passed)", cost_s=300),
)


@dataclass(frozen=True)
class Finding:
    figure: Figure
    line: int          # 1-based line of the quote, 0 when not found
    problem: str

    def __str__(self) -> str:
        where = f"{self.figure.doc}:{self.line}" if self.line else self.figure.doc
        return f"{where} {self.figure.name}: {self.problem}"


def window(lines: list[str], i: int) -> tuple[int, int]:
    """The lines [lo, hi) a figure on line ``i`` (0-based) may take its command and date from:
    up to :data:`WINDOW_ABOVE` lines above, never across a heading, and a few below."""
    lo = i
    while lo > 0 and i - lo < WINDOW_ABOVE and not lines[lo - 1].startswith("#"):
        lo -= 1
    hi = i + 1
    while hi < len(lines) and hi - i <= WINDOW_BELOW and not lines[hi].startswith("#"):
        hi += 1
    return lo, hi


def locate(fig: Figure, root: Path = ROOT) -> tuple[list[str], int | None]:
    """The doc's lines and the (0-based) line quoting ``fig`` next to its command, else the
    first line quoting it at all (None: not quoted)."""
    lines = (root / fig.doc).read_text().splitlines()
    quoting = [i for i, line in enumerate(lines) if fig.quoted in line]
    for i in quoting:
        lo, hi = window(lines, i)
        if any(fig.command in line for line in lines[lo:hi]):
            return lines, i
    return lines, quoting[0] if quoting else None


def check(fig: Figure, root: Path = ROOT) -> Finding | None:
    """Is ``fig`` quoted, with its command and a date next to it?"""
    if not (root / fig.doc).exists():
        return Finding(fig, 0, "the file is gone")
    lines, i = locate(fig, root)
    if i is None:
        return Finding(fig, 0, f"{fig.quoted!r} is not quoted any more (update FIGURES)")
    lo, hi = window(lines, i)
    near = lines[lo:hi]
    if not any(fig.command in line for line in near):
        return Finding(fig, i + 1, f"{fig.quoted!r} without its command `{fig.command}` next "
                                   "to it")
    if not any(DATE.search(line) for line in near):
        return Finding(fig, i + 1, f"{fig.quoted!r} without a date (YYYY-MM-DD) next to it")
    return None


def argv_of(command: str) -> list[str]:
    words = shlex.split(command)
    if words[0] == "raptor":
        return [sys.executable, "-m", "raptor", *words[1:]]
    if words[0] == "python":
        return [sys.executable, *words[1:]]
    return [str(ROOT / words[0]) if (ROOT / words[0]).exists() else words[0], *words[1:]]


def produce(fig: Figure, timeout_s: float,
            outputs: dict[tuple[str, str], tuple[int, str]] | None = None) -> str:
    """Run ``fig``'s command (once per command and folder kind when given ``outputs``, its
    cache) and read the figure from its output (raises RuntimeError)."""
    key = (fig.command, fig.cwd)
    if outputs is not None and key in outputs:
        code, text = outputs[key]
    else:
        code, text = _run(fig, timeout_s)
        if outputs is not None:
            outputs[key] = (code, text)
    m = re.search(fig.pattern, text)
    if m is None:
        tail = text.strip().splitlines()[-1:] or ["no output"]
        raise RuntimeError(f"`{fig.command}` (exit {code}) printed no figure: {tail[0]}")
    return fig.render(m.groups())


def _run(fig: Figure, timeout_s: float) -> tuple[int, str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    with tempfile.TemporaryDirectory(prefix="docfigures-") as tmp:
        cwd = ROOT if fig.cwd == "repo" else Path(tmp)
        try:
            proc = subprocess.run(["nice", "-n", "10", *argv_of(fig.command)], cwd=cwd, env=env,
                                  capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired as exc:
            raise RuntimeError(f"`{fig.command}` took longer than {timeout_s:g} s") from exc
    return proc.returncode, proc.stdout + proc.stderr


def update(fig: Figure, fresh: str, today: str, root: Path = ROOT) -> None:
    """Write ``fresh`` in place of the quoted figure and ``today`` as the date nearest above
    it in its window."""
    path = root / fig.doc
    lines, i = locate(fig, root)
    assert i is not None
    lines[i] = lines[i].replace(fig.quoted, fresh, 1)
    lo, hi = window(lines, i)
    for j in [*range(i, lo - 1, -1), *range(i + 1, hi)]:
        if DATE.search(lines[j]):
            lines[j] = DATE.sub(today, lines[j], count=1)
            break
    path.write_text("\n".join(lines) + "\n")


def register(fig: Figure, fresh: str, source: Path = Path(__file__)) -> None:
    """Write ``fresh`` as ``fig``'s quoted text in :data:`FIGURES` (this file)."""
    text = source.read_text()
    at = text.index(f'Figure("{fig.name}",')
    head, tail = text[:at], text[at:]
    source.write_text(head + tail.replace(f'"{fig.quoted}"', f'"{fresh}"', 1))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.docfigures",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--check", action="store_true",
                   help="run nothing: every figure quoted, with its command and a date")
    p.add_argument("--only", action="append", metavar="NAME", default=[],
                   help="these figures only (repeatable), whatever their cost")
    p.add_argument("--max-seconds", type=float, default=60.0, metavar="S",
                   help="re-run only commands that cost at most S (default 60)")
    p.add_argument("--update", action="store_true",
                   help="write fresh figures and today's date into the docs")
    p.add_argument("--list", action="store_true", help="list the registered figures")
    args = p.parse_args(argv)
    names = {f.name for f in FIGURES}
    for name in args.only:
        if name not in names:
            p.error(f"--only: no figure {name!r} (python -m tools.docfigures --list)")
    if args.max_seconds <= 0:
        p.error(f"--max-seconds: must be > 0, got {args.max_seconds:g}")
    if args.list:
        for f in FIGURES:
            print(f"{f.name:<22} {f.doc:<18} {f.quoted!r:<26} ~{f.cost_s:>5.0f} s  "
                  f"`{f.command}`")
        return 0
    problems = [x for x in map(check, FIGURES) if x is not None]
    for x in problems:
        print(f"misplaced {x}")
    if args.check:
        print(f"{len(FIGURES) - len(problems)} of {len(FIGURES)} figures quoted with their "
              "command and date")
        return 1 if problems else 0
    chosen = [f for f in FIGURES if (f.name in args.only if args.only
                                     else f.cost_s <= args.max_seconds)]
    stale = 0
    outputs: dict[tuple[str, str], tuple[int, str]] = {}
    today = datetime.datetime.now(datetime.UTC).date().isoformat()
    for f in chosen:
        try:
            fresh = produce(f, max(60.0, 4 * f.cost_s), outputs)
        except RuntimeError as exc:
            stale += 1
            print(f"failed {f.doc} {f.name}: {exc}", flush=True)
            continue
        _, i = locate(f)
        line = 0 if i is None else i + 1
        if fresh == f.quoted:
            print(f"fresh {f.doc}:{line} {f.name}: {f.quoted!r}", flush=True)
            continue
        stale += 1
        print(f"stale {f.doc}:{line} {f.name}: quotes {f.quoted!r}, `{f.command}` now gives "
              f"{fresh!r}", flush=True)
        if args.update and i is not None:
            update(f, fresh, today)
            register(f, fresh)
            print(f"  updated {f.doc}:{line} and its entry in tools/docfigures.py")
    skipped = len(FIGURES) - len(chosen)
    print(f"{len(chosen) - stale} of {len(chosen)} re-run figures fresh"
          + (f"; {skipped} not re-run (cost above {args.max_seconds:g} s: --max-seconds, "
             "--only)" if skipped else ""))
    return 1 if stale or problems else 0


if __name__ == "__main__":
    sys.exit(main())
