"""``python -m tools.faults.flood``: a laptop that floods a robot's command queryables.

Sends ``--rate`` queries per second for ``--duration`` seconds (wall clock) through a Zenoh
client session: a mix of ``status`` requests and malformed ones (non-JSON bytes, unknown
fields, wrong types, unknown verbs — never a payload that would be a valid motion command, so
the flood cannot stop the mission by being obeyed). Prints one JSON line: queries sent,
replies by kind (``ok`` or the error code), and queries that ended without a reply.
"""

from __future__ import annotations

import argparse
import json
import random
import threading
import time

from raptor.link.codec import encode_request
from raptor.link.config import Mode, ZenohSettings, open_session
from raptor.link.keys import RobotKeys

#: a well-formed status request (``{}`` alone lacks the schema: it would be malformed too)
STATUS = encode_request("status", {})

MALFORMED: list[tuple[str, bytes]] = [
    ("start", b"\xff\xfe not json"),
    ("set-pose", b'{"x_m": "one", "y_m": 0, "yaw_rad": 0}'),
    ("pause", b'{"reason": 7}'),
    ("estop", b'{"bogus": true}'),
    ("stop", b"[1, 2, 3]"),
    ("resume", b'{"resume": {"deep": [1, {"x": null}]}}'),
    ("no-such-verb", b"{}"),
    ("plan", b'{"plan": {"schema": "raptor.plan/1", "motions": []}}'),
    ("start", b'{"plan_id": 12}'),
    ("set-pose", b'{"x_m": 1e999, "y_m": 0, "yaw_rad": 0}'),
]


def main(argv: list[str] | None = None) -> int:
    import zenoh

    p = argparse.ArgumentParser(prog="python -m tools.faults.flood")
    p.add_argument("--connect", required=True, metavar="ENDPOINT")
    p.add_argument("--robot", required=True)
    p.add_argument("--rate", type=float, default=1000.0, help="queries per second")
    p.add_argument("--duration", type=float, default=5.0, help="seconds (wall)")
    p.add_argument("--malformed", type=float, default=0.5, help="fraction malformed")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    keys = RobotKeys(args.robot)
    session = open_session(ZenohSettings(mode=Mode.CLIENT, connect=(args.connect,)))
    rng = random.Random(args.seed)
    lock = threading.Lock()
    counts: dict[str, int] = {}
    replied = [0]

    def on_reply(reply: zenoh.Reply) -> None:
        sample = reply.ok if reply.ok is not None else reply.err
        try:
            doc = json.loads(sample.payload.to_bytes())
            kind = "ok" if doc.get("ok") is True else str(doc["error"]["code"])
        except (ValueError, KeyError, TypeError):
            kind = "undecodable"
        with lock:
            counts[kind] = counts.get(kind, 0) + 1

    def on_done() -> None:
        with lock:
            replied[0] += 1

    sent = 0
    t0 = time.monotonic()
    period = 1.0 / args.rate
    while (now := time.monotonic()) - t0 < args.duration:
        due = int((now - t0) / period) + 1
        while sent < due:
            if rng.random() < args.malformed:
                verb, payload = rng.choice(MALFORMED)
            else:
                verb, payload = "status", STATUS
            session.get(f"{keys.base}/cmd/{verb}", zenoh.handlers.Callback(on_reply, on_done),
                        payload=payload, timeout=5.0,
                        consolidation=zenoh.ConsolidationMode.NONE)
            sent += 1
        time.sleep(0.001)
    elapsed = time.monotonic() - t0
    deadline = time.monotonic() + 6.0
    while time.monotonic() < deadline:
        with lock:
            if replied[0] >= sent:
                break
        time.sleep(0.05)
    session.close()
    with lock:
        answered = sum(counts.values())
        print(json.dumps({"sent": sent, "elapsed_s": round(elapsed, 2),
                          "rate_hz": round(sent / elapsed, 1), "replies": counts,
                          "answered": answered, "no_reply": sent - answered}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
