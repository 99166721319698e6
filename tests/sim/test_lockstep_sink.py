"""The lockstep's FollowingLink is a whole telemetry sink: every call the runtime's publisher
makes exists and reaches the inner link (a missing ``publish_obstacle`` crashed the runtime on
its first blocked detection in a lockstep demo on b3-l-shape)."""

import inspect

from raptor.runtime.api import TelemetrySink
from raptor.sim.lockstep import FollowingLink


class Recorder:
    def __init__(self) -> None:
        self.calls: list[tuple[str, dict]] = []

    def __getattr__(self, name: str):
        return lambda doc: self.calls.append((name, doc))


def test_following_link_implements_every_sink_call_and_forwards_it():
    names = [n for n, _ in inspect.getmembers(TelemetrySink, inspect.isfunction)
             if n.startswith("publish_")]
    assert "publish_obstacle" in names
    inner = Recorder()
    link = FollowingLink(inner)  # type: ignore[arg-type]
    for n in names:
        getattr(link, n)({"what": n})
    assert inner.calls == [(n, {"what": n}) for n in names]
    assert link.obstacles == [{"what": "publish_obstacle"}]
