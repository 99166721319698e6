"""A client written the way the vendor's Python library talks (blocking pyserial, a write per
field, byte-by-byte reads, any ack byte accepted) works against the simulator unchanged."""

import asyncio
import binascii
import struct

import serial

from drivers.roboclaw.sim import RoboclawSim
from drivers.transport import PtyDevice


class VendorStyleClient:
    def __init__(self, path):
        self.port = serial.Serial(path, 38400, timeout=1.0, inter_byte_timeout=0.01)
        self.crc = 0

    def _send(self, data):
        self.crc = binascii.crc_hqx(data, self.crc)
        self.port.write(data)

    def _read(self, n):
        data = self.port.read(n)
        assert len(data) == n, "timeout"
        self.crc = binascii.crc_hqx(data, self.crc)
        return data

    def _check_crc(self):
        expect = self.crc
        got = struct.unpack(">H", self.port.read(2))[0]
        return got == expect

    def write(self, address, cmd, *fields):
        self.port.reset_input_buffer()
        self.crc = 0
        self._send(bytes((address, cmd)))
        for fmt, value in fields:
            self._send(struct.pack(">" + fmt, value))
        self.port.write(struct.pack(">H", self.crc))
        return len(self.port.read(1)) == 1

    def read(self, address, cmd, fmt):
        self.port.reset_input_buffer()
        self.crc = 0
        self._send(bytes((address, cmd)))
        values = [struct.unpack(">" + f, self._read(struct.calcsize(f)))[0] for f in fmt]
        return values if self._check_crc() else None

    def read_version(self, address):
        self.port.reset_input_buffer()
        self.crc = 0
        self._send(bytes((address, 21)))
        text = b""
        for _ in range(48):
            byte = self._read(1)
            if byte == b"\x00":
                break
            text += byte
        return text.decode() if self._check_crc() else None


def session(path):
    c = VendorStyleClient(path)
    try:
        version = c.read_version(0x80)
        assert c.write(0x80, 22, ("I", 1000))  # set encoder M1
        assert c.write(0x80, 37, ("i", 1500), ("i", -1500))
        encoders = c.read(0x80, 78, "ii")
        status = c.read(0x80, 90, "I")
        volts = c.read(0x80, 24, "H")
        return version, encoders, status, volts
    finally:
        c.port.close()


async def test_vendor_style_client(tmp_path):
    device = PtyDevice("sim", link=tmp_path / "rc")
    await device.open()
    # A blocking client in a thread can stall > 10 ms between its per-field writes on a loaded
    # machine; the reference asks for a configurable packet timeout for exactly this.
    sim = RoboclawSim(device, packet_timeout_s=0.1)
    task = asyncio.create_task(sim.serve())
    try:
        version, encoders, status, volts = await asyncio.to_thread(session, device.path)
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await device.close()
    assert version == "USB Roboclaw 2x7a v4.2.8\n"
    assert encoders is not None and encoders[0] >= 1000 and encoders[1] <= 0
    assert status == [0] and volts == [120]
    assert sim.motors[0].commanded_qpps == 1500 and sim.motors[1].commanded_qpps == -1500
