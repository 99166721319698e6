"""tools/demo_under_load: the figure line and table it reports (the runs themselves take
minutes each: run the tool, see docs/sim.md)."""

from __future__ import annotations

import pytest

from tools import demo_under_load as dul


def _result(k: int, state: str = "done", cov: float | None = 99.9, code: int = 0,
            reason: str = "", advice: tuple[str, ...] = ()) -> dul.RunResult:
    return dul.RunResult(k, code, state, reason, cov, 200.0 + k, 0.8, 900, True, "", advice)


def test_the_figure_counts_only_runs_done_and_gives_each_wall_time():
    results = [_result(1, cov=99.95), _result(2, cov=99.90),
               _result(3, "fault", None, 1, "control loop off its 20 ms schedule",
                       ("lower --speed",))]
    line = dul.figure_line(results, busy=2)
    assert line.startswith("2 of 3 runs done with the console and a headless Chromium page")
    assert "2 × `yes > /dev/null`" in line
    assert "true coverage 99.90–99.95 % (median 99.93 %)" in line
    assert "wall time each (planning included) 201, 202, 203 s" in line
    table = dul._table(results)
    assert "control loop off its 20 ms schedule; lower --speed" in table.splitlines()[3]


@pytest.mark.parametrize("argv, message", [(["--runs", "0"], "--runs"),
                                           (["--busy", "-1"], "--busy")])
def test_bad_options_are_refused(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        dul.run(argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err
