"""tools/docfigures: the docs' registered figures stand with their command and date (the CI
check), and a re-run tells a stale figure from a fresh one."""

from __future__ import annotations

import dataclasses

import pytest

from tools import docfigures as df

DOC = """# Title

Some text. Measured on 2026-12-17 with `python -c "print('cover 97.5 %')"`:

| what | figure |
|---|---|
| coverage | 97.5 % |

## Other

An old figure 12.0 m without anything.
"""
FIG = df.Figure("t", "doc.md", "97.5 %", "python -c \"print('cover 97.5 %')\"",
                r"cover (\d+\.\d+) %", "{:.1f} %", cost_s=1)


def test_every_registered_figure_is_quoted_with_its_command_and_date():
    assert df.main(["--check"]) == 0


def test_check_names_what_is_missing(tmp_path):
    (tmp_path / "doc.md").write_text(DOC)
    assert df.check(FIG, tmp_path) is None
    undated = DOC.replace("Measured on 2026-12-17 with", "Measured with")
    (tmp_path / "doc.md").write_text(undated)
    assert "without a date" in str(df.check(FIG, tmp_path))
    lone = dataclasses.replace(FIG, quoted="12.0 m")
    (tmp_path / "doc.md").write_text(DOC)
    found = df.check(lone, tmp_path)
    assert found is not None and found.line == 11 and "without its command" in found.problem
    gone = dataclasses.replace(FIG, quoted="99.9 %")
    assert "not quoted any more" in str(df.check(gone, tmp_path))


def test_a_rerun_reads_the_figure_and_update_writes_it_with_todays_date(tmp_path):
    assert df.produce(FIG, timeout_s=60) == "97.5 %"
    moved = dataclasses.replace(FIG, command="python -c \"print('cover 98.25 %')\"")
    (tmp_path / "doc.md").write_text(DOC.replace(FIG.command, moved.command))
    fresh = df.produce(moved, timeout_s=60)
    assert fresh == "98.2 %"   # the format the doc uses
    df.update(moved, fresh, "2027-01-02", tmp_path)
    text = (tmp_path / "doc.md").read_text()
    assert "| coverage | 98.2 % |" in text and "Measured on 2027-01-02 with" in text
    source = tmp_path / "figures.py"
    source.write_text('X = (Figure("a", "doc.md", "97.5 %"),\n'
                      '     Figure("t", "doc.md", "97.5 %"))\n')
    df.register(moved, fresh, source)
    assert source.read_text().splitlines()[1] == '     Figure("t", "doc.md", "98.2 %"))'
    broken = dataclasses.replace(FIG, command="python -c \"print('nothing')\"")
    with pytest.raises(RuntimeError, match="printed no figure"):
        df.produce(broken, timeout_s=60)


def test_unknown_figure_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        df.main(["--only", "nonsense"])
    assert exc.value.code == 2 and "no figure 'nonsense'" in capsys.readouterr().err
