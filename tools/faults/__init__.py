"""The fault campaign (issue 10): ``tools/faults/run --short|--long``; see docs/faults.md."""
