import subprocess
import sys


def test_help_lists_subcommands():
    out = subprocess.run(
        [sys.executable, "-m", "raptor", "--help"], capture_output=True, text=True, check=True
    )
    assert "raptor" in out.stdout
