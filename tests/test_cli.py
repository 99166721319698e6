import subprocess
import sys


def test_help_lists_subcommands():
    out = subprocess.run(
        [sys.executable, "-m", "raptor", "--help"], capture_output=True, text=True, check=True
    )
    assert "raptor" in out.stdout


def test_run_refuses_a_bad_option_before_importing_the_runtime(tmp_path):
    """`raptor run --speed 0` is refused at once: the runtime's imports (filterpy pulls in scipy,
    seconds on a Pi) come only after the options are checked."""
    code = (
        "import argparse, sys\n"
        "from raptor.errors import UsageError\n"
        "from raptor.programs import run\n"
        "args = argparse.Namespace(config='x.toml', plan=None, start=False, speed=0.0,\n"
        "                          log_level='info')\n"
        "try:\n"
        "    run.run(args)\n"
        "except UsageError as exc:\n"
        "    print(exc)\n"
        "print('filterpy' in sys.modules, 'raptor.runtime.app' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=tmp_path)
    assert "--speed" in out.stdout
    assert out.stdout.strip().endswith("False False")
