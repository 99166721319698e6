"""`raptor plan`: find the camera mounting and zig-zag for a bed, or evaluate one given design.

The options are turned into a request for :func:`raptor.footprint.service.plan_request` (the same
code path the Zenoh planner service uses); its validation errors name the request key, which is
mapped back to the option here, so every bad value gives one line naming the option and the
allowed range (exit 2). Options are parsed as strings on purpose: argparse's own type errors
print a usage block, not one line.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import signal
import sys
import tempfile
import time
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path
from typing import TextIO

from raptor.errors import UsageError

#: request key -> command-line option
OPTION_OF = {
    "bed": "--bed", "camera.height_m": "--camera-height", "camera.fov_rad": "--fov",
    "bounds.x_m": "--x-bounds", "bounds.y_m": "--y-bounds", "bounds.alpha_rad": "--alpha-bounds",
    "bounds.beta_rad": "--beta-bounds", "robot": "--robot-size", "model": "--model",
    "rows": "--rows", "design": "--design", "algorithm": "--algorithm", "pop": "--pop",
    "gens": "--gens", "seed": "--seed", "workers": "--workers", "select": "--select",
    "max_path_m": "--max-path", "evaluate": "--evaluate", "max_time_s": "--max-time",
    "max_energy_wh": "--max-energy", "coverage_margin": "--coverage-margin", "dask": "--dask",
    "bed_file": "--bed-file", "robot_config": "--robot-config", "refine": "--refine",
}


#: values such as ``-0.1499,-0.0999,0.0002,0.685`` or ``-4x2`` are values, not options
_NEGATIVE_VALUE = re.compile(r"^-\d*\.?\d+(e-?\d+)?([,x]-?\d*\.?\d+(e-?\d+)?)*$")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p._negative_number_matcher = _NEGATIVE_VALUE
    p.add_argument("--bed", metavar="LxB", help="bed length x width in m (4x2): an empty "
                   "rectangle, exactly the bed file with that outline")
    p.add_argument("--bed-file", metavar="FILE|NAME",
                   help="a raptor.bed/1 file, or a shipped bed by name (b3-l-shape)")
    p.add_argument("--model", default="ceiling",
                   help="ceiling (the planner of every bed) | paper (the paper's closed form) "
                   "| true (the older single-cell zig-zag); paper and true: an empty rectangle "
                   "only, for comparison")
    p.add_argument("--design", metavar="X,Y,ALPHA,BETA",
                   help="evaluate this design (m, m, rad, rad) instead of optimising")
    p.add_argument("--algorithm", default="nsga2", help="nsga2 | moead")
    p.add_argument("--pop", help="population size (ceiling: by the bed's area; else 100)")
    p.add_argument("--gens", help="generations (ceiling: by the bed's area; else 50)")
    p.add_argument("--seed", default="1", help="random seed (1); same seed, same result")
    p.add_argument("--workers", help="processes evaluating each generation (min(2, CPUs); "
                   "the paper model runs in-process)")
    p.add_argument("--select", help="knee | min-area | min-path | max-coverage | quickest "
                   "(paper model: knee, else quickest)")
    p.add_argument("--max-path", metavar="M", help="only select designs with a path <= M metres")
    p.add_argument("--max-time", metavar="S", help="only select plans whose mission takes <= S s")
    p.add_argument("--max-energy", metavar="WH", help="only select plans using <= WH watt-hours")
    p.add_argument("--coverage-margin", metavar="SHARE",
                   help="quickest: plans missing at most SHARE of the target more than the best "
                   "(ceiling 0.005, true 0.001 = 0.1 percentage points)")
    p.add_argument("--refine", metavar="N",
                   help="ceiling model: N evaluations of a local search after NSGA-II, shared "
                   "by the sweep directions, around the selected design (default 0: none)")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="evaluate populations on the Dask scheduler at ADDRESS "
                   "(e.g. tcp://127.0.0.1:8786) instead of local processes")
    p.add_argument("--rows", default="floor", help="paper model's row count rule: floor | round")
    p.add_argument("--out", metavar="plan.json", help="write the plan document here")
    p.add_argument("--evaluate", action="store_true",
                   help="also measure the selected plan's true coverage")
    p.add_argument("--coverage-plot", metavar="map.png", help="draw the missed area")
    p.add_argument("--plots", metavar="DIR", help="write Pareto-front and path plots here")
    p.add_argument("--camera-height", metavar="M", help="camera height z in m (0.2251)")
    p.add_argument("--fov", metavar="RAD", help="field of view θ in rad, in (0, pi) (0.92412)")
    for name, what in (("x", "m"), ("y", "m"), ("alpha", "rad"), ("beta", "rad")):
        p.add_argument(f"--{name}-bounds", metavar="MIN,MAX", help=f"bounds of {name} in {what}")
    p.add_argument("--robot-size", metavar="LxW", help="robot body length x width in m (0.39x0.35)")
    p.add_argument("--robot-config", metavar="FILE",
                   help="the robot the time and energy predictions are for: a raptor.toml "
                   "(its limits, track_slip_factor and [energy]) or the [energy] table "
                   "`raptor energy fit` writes (default: systemd/raptor.toml's defaults)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress on stderr (the summary still goes to stdout)")


def _floats(text: str, option: str, n: int, sep: str, what: str) -> list[float]:
    parts = text.lower().split(sep)
    try:
        values = [float(v) for v in parts]
    except ValueError:
        values = []
    if len(values) != n:
        raise UsageError(option, f"must be {what}, got {text!r}")
    return values


def _int(text: str, option: str) -> int | str:
    try:
        return int(text)
    except ValueError:
        return text


def build_request(args: argparse.Namespace) -> dict:
    request: dict = {
        "model": args.model, "algorithm": args.algorithm, "rows": args.rows,
        "seed": _int(args.seed, "--seed"),
        "select": args.select, "evaluate": bool(args.evaluate or args.coverage_plot),
    }
    if args.bed_file is not None:
        if args.bed is not None:
            raise UsageError("--bed-file", "give --bed LxB or --bed-file, not both")
        from raptor.bed import BedError, load_bed
        try:
            request["bed_file"] = load_bed(args.bed_file).to_json()
        except BedError as exc:
            raise UsageError("--bed-file", str(exc)) from None
    else:
        bed = _floats(args.bed or "4x2", "--bed", 2, "x",
                      "LxB in metres, e.g. 4x2, each in (0, 100]")
        request["bed"] = {"length_m": bed[0], "width_m": bed[1]}
    for key in ("pop", "gens"):
        if getattr(args, key) is not None:
            request[key] = _int(getattr(args, key), f"--{key}")
    if args.workers is not None:
        request["workers"] = _int(args.workers, "--workers")
    if args.refine is not None:
        request["refine"] = _int(args.refine, "--refine")
    if args.max_path is not None:
        request["max_path_m"] = _floats(args.max_path, "--max-path", 1, ",",
                                        "a path length in metres (> 0)")[0]
    if args.max_time is not None:
        request["max_time_s"] = _floats(args.max_time, "--max-time", 1, ",",
                                        "a mission time in seconds (> 0)")[0]
    if args.max_energy is not None:
        request["max_energy_wh"] = _floats(args.max_energy, "--max-energy", 1, ",",
                                           "an energy in watt-hours (> 0)")[0]
    if args.coverage_margin is not None:
        request["coverage_margin"] = _floats(args.coverage_margin, "--coverage-margin", 1, ",",
                                             "a share of the target area in [0, 1]")[0]
    if args.dask is not None:
        request["dask"] = args.dask
    camera = {}
    if args.camera_height is not None:
        camera["height_m"] = _floats(args.camera_height, "--camera-height", 1, ",",
                                     "a height in metres in (0, 10]")[0]
    if args.fov is not None:
        camera["fov_rad"] = _floats(args.fov, "--fov", 1, ",", "an angle in rad in (0, pi)")[0]
    if camera:
        request["camera"] = camera
    bounds = {}
    for name, key in (("x", "x_m"), ("y", "y_m"), ("alpha", "alpha_rad"), ("beta", "beta_rad")):
        text = getattr(args, f"{name}_bounds")
        if text is not None:
            bounds[key] = _floats(text, f"--{name}-bounds", 2, ",", "MIN,MAX with MIN <= MAX")
    if bounds:
        request["bounds"] = bounds
    if args.robot_size is not None:
        size = _floats(args.robot_size, "--robot-size", 2, "x",
                       "LxW in metres, e.g. 0.39x0.35, each in (0, 10]")
        request["robot"] = {"length_m": size[0], "width_m": size[1]}
    if args.robot_config is not None:
        request["robot_config"] = _robot_config(args.robot_config)
    if args.design is not None:
        request["design"] = _floats(args.design, "--design", 4, ",",
                                    "x,y,alpha,beta (m, m, rad, rad) within the bounds")
    return request


def _robot_config(path: str) -> dict:
    from raptor.errors import ConfigError
    from raptor.footprint.robot_config import load_robot_config
    try:
        return load_robot_config(path)
    except ConfigError as exc:
        raise UsageError("--robot-config", str(exc)) from None


class Progress:
    """What a long planning run shows on stderr: generation (or, during the ceiling planner's
    refinement, ``refine k/N`` evaluations), best coverage so far (with its path or the
    selected plan's time), elapsed time and ETA. On a terminal one line redrawn in place;
    otherwise a plain line every ``every_s`` (none for a run shorter than that), one when the
    refinement starts and one at the end; nothing with ``quiet``. ``nsga2_share``: the
    fraction of the run the generations make up (the rest is the refinement's)."""

    def __init__(self, gens: int, stream: TextIO | None = None, quiet: bool = False,
                 every_s: float = 5.0, clock: Callable[[], float] = time.monotonic,
                 nsga2_share: float = 1.0) -> None:
        self.stream = stream or sys.stderr
        self.gens, self.quiet, self.every_s, self.clock = max(1, gens), quiet, every_s, clock
        self.nsga2_share = nsga2_share
        self.refining = False
        self.tty = self.stream.isatty()
        self.t0 = clock()
        self.last_line_t = -math.inf
        self.best: dict[str, float] = {}
        self.drawn = False
        self.fraction = 0.0

    def report(self, best: dict[str, float]) -> None:
        self.best = best

    def __call__(self, fraction: float) -> None:
        if self.quiet:
            return
        self.fraction = fraction
        now = self.clock()
        line = self.line(now)
        started = "refine_evals" in self.best and not self.refining
        self.refining = self.refining or started
        if self.tty:
            self.stream.write("\r" + line.ljust(78))
            self.drawn = True
        elif (started or now - max(self.last_line_t, self.t0) >= self.every_s
              or (fraction >= 1.0 and self.last_line_t > -math.inf)):
            self.stream.write(line + "\n")
            self.last_line_t = now
        self.stream.flush()

    def line(self, now: float) -> str:
        elapsed = now - self.t0
        if "refine_evals" in self.best:
            parts = [f"planning: refine {int(self.best['refined'])}/"
                     f"{int(self.best['refine_evals'])}"]
        else:
            done = min(1.0, self.fraction / self.nsga2_share) if self.nsga2_share > 0 else 1.0
            parts = [f"planning: gen {min(self.gens, round(done * self.gens))}/{self.gens}"]
        if "coverage_fraction" in self.best:
            best = f"best coverage {100 * self.best['coverage_fraction']:.2f} %"
            if "time_s" in self.best:
                best += f" in {self.best['time_s']:.1f} s"
            elif "path_length_m" in self.best:
                best += f" at {self.best['path_length_m']:.2f} m"
            parts.append(best)
        eta = (elapsed / self.fraction * (1.0 - self.fraction)) if self.fraction > 0 else None
        parts.append(f"{_mmss(elapsed)} elapsed" + (f", ETA {_mmss(eta)}" if eta is not None
                                                     and self.fraction < 1.0 else ""))
        return "   ".join(parts)

    def close(self) -> None:
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
            self.drawn = False


def _mmss(seconds: float) -> str:
    s = max(0, round(seconds))
    return f"{s // 60}:{s % 60:02d}"


def summary(doc: dict) -> str:
    d, o, z = doc["design"], doc["objectives"], doc["zigzag"]
    lines = [
        f"model: {doc['model']}   bed: "
        + (f"{doc['bed']['name']} ({doc['bed']['length_m']:g} x {doc['bed']['width_m']:g} m "
           "bounds)" if "name" in doc["bed"] else
           f"{doc['bed']['length_m']:g} x {doc['bed']['width_m']:g} m"),
        f"design: x = {d['x_m']:.4f} m, y = {d['y_m']:.4f} m, "
        f"alpha = {d['alpha_rad']:.4f} rad, beta = {d['beta_rad']:.4f} rad",
    ]
    if "l_m" in z:
        lines.append(f"l: {z['l_m']:.4f} m   b: {z['b_m']:.4f} m")
    lines.append(f"n_rows: {z['n_rows']}")
    if "row_length_m" in z:
        lines += [f"S_row: {z['row_length_m']:.4f} m",
                  f"S_transition: {z['transition_length_m']:.4f} m"]
    lines += [f"path: {o['path_length_m']:.4f} m",
              f"area missed: {o['area_missed_m2']:.4f} m2"]
    c = doc.get("ceiling")
    if c:
        lines.append(f"ceiling: {c['cells']} cells, sweep {c['sweep_rad']:.3f} rad   visible "
                     f"target {c['visible_m2']:.3f} m2 (unseeable {c['unseeable_m2']:.4f} m2), "
                     f"{100 * c['coverage_visible']:.2f} % of it seen")
    pred = doc.get("predicted")
    if pred:
        lines.append(f"predicted mission: {pred['time_s']:.1f} s, {pred['energy_wh']:.2f} Wh, "
                     f"turning {pred['turn_rad']:.1f} rad")
    if "driven_path_length_m" in z:
        lines.append(f"driven path (return rows inside the bed): "
                     f"{z['driven_path_length_m']:.4f} m")
    alg = doc.get("algorithm")
    if alg:
        lines.append(f"algorithm: {alg['name']} pop {alg['pop']} gens {alg['gens']} seed "
                     f"{alg['seed']}   front: {len(doc['front'])} designs   "
                     f"select: {doc['selection']['rule']}   wall: {doc['wall_s']:.3f} s")
    tc = doc.get("true_coverage")
    if tc:
        lines.append(f"true coverage: {100 * tc['coverage_fraction']:.2f} %   "
                     f"true area missed: {tc['area_missed_m2']:.4f} m2")
        occ = tc.get("with_occlusion")
        if occ:
            lines.append(f"  with the body's occlusion: {100 * occ['coverage_fraction']:.2f} %")
        tr = tc.get("tracking_error")
        if tr:
            lines.append(f"  rows driven +-{100 * tr['tracking_m']:g} cm off their line "
                         f"({tr['draws']} draws): mean {100 * tr['mean_fraction']:.2f} %, "
                         f"5th percentile {100 * tr['p05_fraction']:.2f} %, "
                         f"worst {100 * tr['min_fraction']:.2f} %")
    return "\n".join(lines)


class Interrupted(KeyboardInterrupt):
    """SIGTERM turned into the same unwinding as a Ctrl-C (pools are terminated on the way)."""


def _raise_interrupted(signum: int, _frame: object) -> None:
    raise Interrupted(signal.Signals(signum).name)


def check_writable(option: str, path: Path, *, directory: bool) -> list[Path]:
    """Refuse an output that cannot be written, before any work: an existing path of the wrong
    kind, or a folder where no file can be created (tried with a temporary file, since
    permission bits do not tell for root or for /proc). Missing folders are created; they are
    returned (outermost first) so that an interrupted run can remove them again."""
    if path.exists() and directory != path.is_dir():
        kind = "a directory" if path.is_dir() else "a file"
        raise UsageError(option, f"cannot write {path}: it is {kind}")
    folder = path if directory else path.absolute().parent
    blocking = next((p for p in (folder, *folder.parents) if p.exists() and not p.is_dir()),
                    None)
    if blocking is not None:
        raise UsageError(option, f"cannot write {path}: {blocking} is not a directory")
    created = [p for p in (folder, *folder.parents) if not p.exists()][::-1]
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        _remove_empty(created)
        raise UsageError(option, f"cannot write {path}: {exc.strerror or exc}") from None
    return created


def _remove_empty(folders: list[Path]) -> None:
    for folder in reversed(folders):
        try:
            folder.rmdir()
        except OSError:
            return


def run(args: argparse.Namespace) -> int:
    """Plan; on the first Ctrl-C or SIGTERM stop the search and its workers, say what was and
    was not written, and exit 130 (SIGINT) or 143 (SIGTERM)."""
    from raptor.footprint import service

    request = build_request(args)
    outputs = [("--out", args.out, False), ("--plots", args.plots, True),
               ("--coverage-plot", args.coverage_plot, False)]
    created: list[Path] = []
    for option, value, directory in outputs:
        if value:
            created += check_writable(option, Path(value), directory=directory)
    written: list[str] = []
    previous = signal.signal(signal.SIGTERM, _raise_interrupted)
    t0 = time.monotonic()
    try:
        try:
            req = service.parse_request(request)           # every value checked now
            progress = Progress(req.gens, quiet=args.quiet,
                                nsga2_share=service.nsga2_share(req))
            try:
                doc = service.plan_request(request, progress=progress, report=progress.report)
            finally:
                progress.close()
        except UsageError as exc:
            option = OPTION_OF.get(exc.option, exc.option)
            raise UsageError(option, str(exc).split(": ", 1)[1]) from None
        _write_outputs(args, doc, written)
    except KeyboardInterrupt as exc:
        name = str(exc) if isinstance(exc, Interrupted) else "SIGINT"
        _remove_empty(created)
        missing = [f"{option} {value}" for option, value, _ in outputs
                   if value and value not in written]
        left = (f"written: {', '.join(written)}" if written else "nothing written")
        if missing:
            left += f"; not written: {', '.join(missing)}"
        print(f"raptor plan: interrupted ({name}) after {time.monotonic() - t0:.1f} s; "
              f"{left}; no worker left running", file=sys.stderr)
        return 143 if name == "SIGTERM" else 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(summary(doc))
    return 0


def _write_outputs(args: argparse.Namespace, doc: dict, written: list[str]) -> None:
    if args.out:
        out = Path(args.out)
        with _writing("--out", out):
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = out.with_name(out.name + ".part")
            tmp.write_text(json.dumps(doc, indent=1) + "\n")
            tmp.replace(out)
        written.append(args.out)
    if args.plots or args.coverage_plot:
        from raptor.footprint import plots
        if args.plots:
            with _writing("--plots", Path(args.plots)):
                plots.write_all(doc, Path(args.plots))
            written.append(args.plots)
        if args.coverage_plot:
            with _writing("--coverage-plot", Path(args.coverage_plot)):
                plots.coverage_map_for(doc, Path(args.coverage_plot))
            written.append(args.coverage_plot)


@contextmanager
def _writing(option: str, path: Path):
    try:
        yield
    except OSError as exc:
        raise UsageError(option, f"cannot write {path}: {exc.strerror or exc}") from None
