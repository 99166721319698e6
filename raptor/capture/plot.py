"""``raptor capture plot``: a run at a glance, from its capture alone (no Foxglove).

Three PNG files from the decoded channels the runtime logs:

* ``trajectory.png``: the estimated path (``/pose`` x, y at 10 Hz), start and end marked, the
  mission state along it in colour, 1:1 axes;
* ``speeds.png``: commanded v and ω (``/tick``, what the mixer was given) against the
  estimator's v and ω (``/pose``), with the mission's transitions marked;
* ``health.png``: the estimator's position σ and health (``/pose``), and the control loop's
  lateness per tick (``/tick`` ``late_s``).

Times are seconds since the capture's start. Returns the files written.
"""

from __future__ import annotations

import bisect
from pathlib import Path
from typing import Any

from raptor.errors import RaptorError

#: health values in the order they are drawn (bottom to top)
HEALTH = ("lost", "degraded", "ok")


def _series(cap: Any, topic: str) -> list[tuple[float, dict]]:
    return [((j.t_ns - cap.start_ns) / 1e9, j.obj) for j in cap.json
            if j.topic == topic and isinstance(j.obj, dict)]


def plot_capture(cap: Any, out_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    poses = _series(cap, "/pose")
    ticks = _series(cap, "/tick")
    states = _series(cap, "/mission/state")
    if not poses and not ticks:
        raise RaptorError("the capture has no /pose or /tick records to plot (a capture of "
                          "serial bytes only, e.g. an import)")
    written = []

    fig, ax = plt.subplots(figsize=(7, 6))
    if poses:
        xs = [p["x_m"] for _, p in poses]
        ys = [p["y_m"] for _, p in poses]
        ax.plot(xs, ys, color="0.6", lw=0.8, zorder=1)
        state_at = _state_lookup(states)
        names = sorted({state_at(t) for t, _ in poses})
        cmap = plt.get_cmap("tab10")
        for i, name in enumerate(names):
            sel = [(p["x_m"], p["y_m"]) for t, p in poses if state_at(t) == name]
            ax.scatter([a for a, _ in sel], [b for _, b in sel], s=4, color=cmap(i % 10),
                       label=name, zorder=2)
        ax.plot(xs[0], ys[0], "go", ms=8, label="start", zorder=3)
        ax.plot(xs[-1], ys[-1], "rs", ms=8, label="end", zorder=3)
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=8, markerscale=2)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("estimated trajectory (/pose)")
    ax.grid(alpha=0.3)
    written.append(_save(fig, out_dir / "trajectory.png"))

    fig, (av, aw) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    if ticks:
        tt = [t for t, _ in ticks]
        av.plot(tt, [k.get("v_m_s") for _, k in ticks], lw=0.8, label="commanded (/tick)")
        aw.plot(tt, [k.get("omega_rad_s") for _, k in ticks], lw=0.8, label="commanded (/tick)")
    if poses:
        tp = [t for t, _ in poses]
        av.plot(tp, [p.get("v_m_s") for _, p in poses], lw=0.8, label="estimated (/pose)")
        aw.plot(tp, [p.get("omega_rad_s") for _, p in poses], lw=0.8, label="estimated (/pose)")
    for a in (av, aw):
        for t, _ in states:
            a.axvline(t, color="0.8", lw=0.6, zorder=0)
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="upper right")
    av.set_ylabel("v [m/s]")
    aw.set_ylabel("ω [rad/s]")
    aw.set_xlabel("time since the capture's start [s]")
    av.set_title("speeds; vertical lines: mission transitions (/mission/state)")
    written.append(_save(fig, out_dir / "speeds.png"))

    fig, (asig, ahl, alate) = plt.subplots(3, 1, figsize=(10, 7), sharex=True,
                                           gridspec_kw={"height_ratios": [3, 1, 2]})
    if poses:
        tp = [t for t, _ in poses]
        asig.plot(tp, [p.get("position_sigma_m") for _, p in poses], lw=0.8)
        levels = {h: i for i, h in enumerate(HEALTH)}
        ahl.step(tp, [levels.get(str(p.get("health")), -1) for _, p in poses], where="post",
                 lw=0.8)
        ahl.set_yticks(range(len(HEALTH)), HEALTH)
        ahl.set_ylim(-0.5, len(HEALTH) - 0.5)
    asig.set_ylabel("position σ [m]")
    asig.set_title("estimator health (/pose) and control-loop lateness (/tick)")
    if ticks:
        alate.plot([t for t, _ in ticks], [1000 * (k.get("late_s") or 0.0) for _, k in ticks],
                   lw=0.6)
    alate.set_ylabel("tick late [ms]")
    alate.set_xlabel("time since the capture's start [s]")
    for a in (asig, ahl, alate):
        a.grid(alpha=0.3)
    written.append(_save(fig, out_dir / "health.png"))
    return written


def _state_lookup(states: list[tuple[float, dict]]):
    times = [t for t, _ in states]
    names = [s.get("state", "?") for _, s in states]
    first = states[0][1].get("previous", "idle") if states else "idle"

    def at(t: float) -> str:
        i = bisect.bisect_right(times, t) - 1
        return first if i < 0 else names[i]
    return at


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise RaptorError(f"cannot write {path}: {exc.strerror or exc}") from exc
    finally:
        plt.close(fig)
    return path
