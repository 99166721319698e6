"""A process that records serial traffic until it is killed (for the kill -9 tests).

``python -m tests.capture.crash_writer DIR [fsize_limit]`` records a RoboClaw-like exchange every
millisecond on a real event loop and prints the loop time of every 20th record after handing it to
the recorder. With ``fsize_limit`` the process may write at most that many bytes to any file
(RLIMIT_FSIZE), which makes the disk fail under the recorder; it then prints the recorder's stats.
"""

from __future__ import annotations

import asyncio
import resource
import signal
import sys
from pathlib import Path

from drivers.transport import TapEvent
from raptor.capture.recorder import Recorder, RecorderConfig


async def main(directory: Path, fsize_limit: int | None) -> None:
    if fsize_limit is not None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize_limit, fsize_limit))
    loop = asyncio.get_running_loop()
    cfg = RecorderConfig(directory, flush_period_s=0.25, compression="none")
    with Recorder(cfg, runtime_config={"test": "crash"}) as rec:
        rec.on_event("front", TapEvent.OPEN, "", loop.time())
        n = 0
        while True:
            rec.on_tx("front", b"\x80\x10", loop.time())
            rec.on_rx("front", bytes(range(n % 200, n % 200 + 7)), loop.time())
            n += 1
            if n % 20 == 0:
                print(f"{loop.time():.6f}", flush=True)
            if fsize_limit is not None and n % 500 == 0:
                st = rec.stats()
                print(f"stats recording={st.recording} disk_errors={st.disk_errors} "
                      f"error={st.error}", flush=True)
                if not st.recording:
                    print("control loop still running", flush=True)
                    return
            await asyncio.sleep(0.001)


if __name__ == "__main__":
    limit = int(sys.argv[2]) if len(sys.argv) > 2 else None
    asyncio.run(main(Path(sys.argv[1]), limit))
