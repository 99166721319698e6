import asyncio
from dataclasses import dataclass

import pytest

from drivers.roboclaw.client import RoboclawClient
from drivers.roboclaw.sim import RoboclawSim
from drivers.transport import PtyDevice, SerialTransport


@dataclass
class Rig:
    device: PtyDevice
    sim: RoboclawSim
    client: RoboclawClient


@pytest.fixture
async def make_rig(tmp_path):
    """Simulator on a real pty (with a udev-like symlink) and a client on the slave side."""
    made = []

    async def make(*, margin_s=0.1, sim_kwargs=None, **client_kwargs) -> Rig:
        device = PtyDevice(f"sim{len(made)}", link=tmp_path / f"roboclaw{len(made)}")
        await device.open()
        sim = RoboclawSim(device, **(sim_kwargs or {}))
        task = asyncio.create_task(sim.serve())
        client = RoboclawClient(SerialTransport(device.path, 38400), margin_s=margin_s,
                                **client_kwargs)
        await client.open()
        made.append((task, client, device))
        return Rig(device, sim, client)

    yield make
    for task, client, device in made:
        await client.close()
        task.cancel()
        try:
            await task
        except asyncio.CancelledError:
            pass
        await device.close()


@pytest.fixture
async def rig(make_rig):
    return await make_rig()
