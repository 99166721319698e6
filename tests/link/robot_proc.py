"""A robot link in its own process, for tests that kill it or run a fleet.

``python -m tests.link.robot_proc SPEC_JSON`` where SPEC has ``robot``, ``settings`` (the
:class:`ZenohSettings` fields; ``auth``/``tls``/``acl`` as objects) and optional ``link_loss``,
``pose_hz``. It runs :class:`MiniRuntime` behind the real link, publishes a moving pose at
``pose_hz`` and the state at 1 Hz, and prints one JSON line ``{"locators": [...]}`` once up.
"""

from __future__ import annotations

import asyncio
import json
import signal
import sys

from raptor.link.config import Acl, Auth, Mode, Tls, ZenohSettings, listening_locators
from raptor.link.keys import RobotKeys
from raptor.link.robot import ZenohRobotLink
from tests.link.mini_runtime import MiniRuntime


def settings_from_spec(d: dict) -> ZenohSettings:
    d = dict(d)
    d["mode"] = Mode(d["mode"])
    for key in ("listen", "connect"):
        d[key] = tuple(d.get(key, ()))
    if d.get("auth"):
        d["auth"] = Auth(**d["auth"])
    if d.get("tls"):
        d["tls"] = Tls(**d["tls"])
    if d.get("acl"):
        d["acl"] = Acl(**{k: tuple(v) for k, v in d["acl"].items()})
    return ZenohSettings(**d)


async def main(spec: dict) -> None:
    loop = asyncio.get_running_loop()
    link = ZenohRobotLink(RobotKeys(spec["robot"], spec.get("prefix", "raptor")),
                          settings_from_spec(spec["settings"]),
                          link_loss=spec.get("link_loss", "continue"))
    runtime = MiniRuntime(link)
    task = asyncio.create_task(link.run(runtime))
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, task.cancel)
    await link.ready.wait()
    locators = (await asyncio.to_thread(listening_locators, link.session)
                if link.settings.listen else [])
    print(json.dumps({"locators": locators}), flush=True)
    period_s = 1.0 / spec.get("pose_hz", 10.0)
    n = 0
    try:
        while not task.done():
            x = 0.5 + 0.01 * (n % 300)
            link.publish_pose({"t_s": loop.time(), "x_m": x, "y_m": 0.5, "yaw_rad": 0.0,
                               "v_m_s": 0.1, "health": "ok"})
            if n % max(1, round(1 / period_s)) == 0:
                link.publish_state(runtime.state_dict())
            n += 1
            await asyncio.sleep(period_s)
    finally:
        task.cancel()
        try:
            await task
        except asyncio.CancelledError:
            pass


if __name__ == "__main__":
    asyncio.run(main(json.loads(sys.argv[1])))
