"""`--dask ADDRESS`: populations evaluated on a Dask cluster give the same front as local
workers; a scheduler that cannot be reached is refused in one line before the search."""

from __future__ import annotations

import json
import socket
import time

import pytest

from raptor.cli import main

pytest.importorskip("distributed")

ARGV = ["plan", "--bed", "3x2", "--model", "true", "--pop", "12", "--gens", "2", "--seed", "3",
        "--quiet"]


def test_dask_cluster_gives_the_local_front(tmp_path, capsys):
    import psutil

    from raptor.footprint.workers import loopback_cluster

    with loopback_cluster(2) as address:
        listening = []
        for proc in [psutil.Process(), *psutil.Process().children(recursive=True)]:
            listening += [c.laddr.ip for c in proc.net_connections() if c.status == "LISTEN"]
        assert listening and set(listening) == {"127.0.0.1"}       # loopback only
        assert main([*ARGV, "--dask", address, "--out", str(tmp_path / "dask.json")]) == 0
    assert main([*ARGV, "--workers", "1", "--out", str(tmp_path / "local.json")]) == 0
    on_dask = json.loads((tmp_path / "dask.json").read_text())
    local = json.loads((tmp_path / "local.json").read_text())
    assert on_dask["front"] == local["front"] and on_dask["motions"] == local["motions"]
    assert on_dask["algorithm"]["n_eval"] == local["algorithm"]["n_eval"] > 0


def test_unreachable_scheduler_is_one_line_before_the_search(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]                   # closed again: nothing listens there
    t0 = time.monotonic()
    assert main([*ARGV, "--dask", f"tcp://127.0.0.1:{port}"]) == 2
    assert time.monotonic() - t0 < 15
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("raptor plan: error: --dask: cannot reach the "
                                               f"Dask scheduler at tcp://127.0.0.1:{port}")


def test_dask_is_refused_for_the_paper_model(capsys):
    assert main(["plan", "--model", "paper", "--dask", "tcp://127.0.0.1:1"]) == 2
    assert "--dask: the paper model" in capsys.readouterr().err


def test_ceiling_planner_on_dask_gives_the_local_front():
    """A bed with features: the ceiling planner's context is scattered once to the workers."""
    from raptor.bed import load_bed
    from raptor.footprint import service
    from raptor.footprint.workers import loopback_cluster

    request = {"pop": 8, "gens": 2, "seed": 3,
               "bed_file": load_bed("b1-rods-4x2").to_json()}
    with loopback_cluster(2) as address:
        on_dask = service.plan_request({**request, "dask": address})
    local = service.plan_request({**request, "workers": 1})
    assert on_dask["model"] == "ceiling"
    assert on_dask["front"] == local["front"] and on_dask["motions"] == local["motions"]
