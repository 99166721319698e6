"""The codec against every worked packet of the protocol reference (§5), both directions."""

import pytest

from drivers.roboclaw.codec import (
    ACK,
    BufferLengths,
    Cmd,
    Currents,
    EncoderFlag,
    EncoderReading,
    Encoders,
    LegacyStatusFlag,
    SpeedReading,
    Speeds,
    StatusFlag,
    VelocityPid,
    encode_firmware,
    encode_reply,
    encode_reply_data,
    encode_request,
    is_idempotent,
    to_fixed,
)
from drivers.roboclaw.crc import crc16
from drivers.roboclaw.errors import AckError, CrcError, FrameError, InvalidArgument
from drivers.roboclaw.parser import Reject, ReplyDecoder, Request, RequestParser, decode_reply


def h(text: str) -> bytes:
    return bytes.fromhex(text)


def test_crc_check_value():
    assert crc16(b"123456789") == 0x31C3


# (request args, request bytes) for writes, all acknowledged with FF.
WRITES = [
    ((0x80, Cmd.SPEED_M1M2, 1000, -1000), "80 25 00 00 03 E8 FF FF FC 18 82 90"),
    ((0x81, Cmd.SPEED_M1M2, 1000, -1000), "81 25 00 00 03 E8 FF FF FC 18 ED D5"),
    ((0x80, Cmd.RESET_ENCODERS), "80 14 49 2D"),
    ((0x80, Cmd.SET_SERIAL_TIMEOUT, 10), "80 0E 0A B9 1F"),
    ((0x80, Cmd.DUTY_M1M2, 16384, -16384), "80 22 40 00 C0 00 E0 DF"),
    ((0x80, Cmd.SPEED_M1, 1500), "80 23 00 00 05 DC C7 42"),
    ((0x80, Cmd.SPEED_ACCEL_M1M2, 5000, 1000, 1000),
     "80 28 00 00 13 88 00 00 03 E8 00 00 03 E8 1C EC"),
    ((0x80, Cmd.BUFFERED_SPEED_ACCEL_DIST_M1M2, 2000, 1000, 500, -1000, 500, 1),
     "80 2E 00 00 07 D0 00 00 03 E8 00 00 01 F4 FF FF FC 18 00 00 01 F4 01 22 D4"),
    ((0x80, Cmd.SET_VELOCITY_PID_M1, to_fixed(0.25), to_fixed(1.0), to_fixed(0.5), 44000),
     "80 1C 00 00 40 00 00 01 00 00 00 00 80 00 00 00 AB E0 26 FA"),
    ((0x80, Cmd.DUTY_ACCEL_M1, 16384, 0), "80 34 40 00 00 00 00 00 0F DA"),
    ((0x80, Cmd.DRIVE_FORWARD_M1, 64), "80 00 40 73 9E"),
]


@pytest.mark.parametrize(("args", "wire"), WRITES)
def test_write_requests_encode_and_parse(args, wire):
    assert encode_request(*args) == h(wire)
    (req,) = RequestParser().feed(h(wire), 0.0)
    assert isinstance(req, Request)
    assert (req.address, req.cmd, req.values) == (args[0], args[1], tuple(args[2:]))
    dec = ReplyDecoder(args[0], args[1])
    assert dec.feed(bytes([ACK])) and dec.value is None


FW_REPLY = ("55 53 42 20 52 6F 62 6F 63 6C 61 77 20 32 78 31 35 61 20 76 34 2E 32 2E 38 0A 00"
            " B1 62")

# (cmd, reply bytes, decoded value, device-side values or None for raw data)
READS = [
    (Cmd.READ_ENCODERS, "00 00 30 39 FF FF FF FE CA 6A", Encoders(12345, -2), (12345, -2)),
    (Cmd.READ_ENCODER_M1, "FF FF FE 0C 02 3D 0D",
     EncoderReading(-500, EncoderFlag.BACKWARD), (-500, 2)),
    (Cmd.READ_SPEED_M1, "FF FF FF 06 01 5E D5", SpeedReading(-250, True), (-250, 1)),
    (Cmd.READ_MAIN_BATTERY, "00 7B F8 06", 12.3, (123,)),
    (Cmd.READ_LOGIC_BATTERY, "00 32 16 DB", 5.0, (50,)),
    (Cmd.READ_CURRENTS, "00 96 FF EC 87 5B", Currents(1.5, -0.2), (150, -20)),
    (Cmd.READ_ISPEEDS, "00 00 03 E8 FF FF FC 18 95 2D", Speeds(1000, -1000), (1000, -1000)),
    (Cmd.READ_TEMPERATURE, "01 1D 1D 3B", 28.5, (285,)),
    (Cmd.READ_SERIAL_TIMEOUT, "0A 8A 2E", 1.0, (10,)),
    (Cmd.READ_BUFFER_LENGTH, "80 80 FD DF", BufferLengths(0x80, 0x80), (0x80, 0x80)),
    (Cmd.READ_VELOCITY_PID_M1, "00 01 00 00 00 00 80 00 00 00 40 00 00 00 AB E0 AB C0",
     VelocityPid(1.0, 0.5, 0.25, 44000), (65536, 32768, 16384, 44000)),
]


@pytest.mark.parametrize(("cmd", "wire", "value", "fields"), READS)
def test_read_replies_decode_and_encode(cmd, wire, value, fields):
    assert encode_request(0x80, cmd) == bytes([0x80, cmd])
    assert decode_reply(0x80, cmd, h(wire)) == value
    assert encode_reply(0x80, cmd, *fields) == h(wire)


def test_read_request_parses_without_crc():
    (req,) = RequestParser().feed(h("80 4E"), 0.0)
    assert req == Request(0x80, Cmd.READ_ENCODERS, (), h("80 4E"))


def test_firmware_reply():
    assert decode_reply(0x80, Cmd.READ_FIRMWARE, h(FW_REPLY)) == "USB Roboclaw 2x15a v4.2.8"
    assert encode_firmware(0x80, "USB Roboclaw 2x15a v4.2.8\n") == h(FW_REPLY)


def test_firmware_without_nul_is_a_frame_error():
    dec = ReplyDecoder(0x80, Cmd.READ_FIRMWARE)
    with pytest.raises(FrameError):
        dec.feed(b"A" * 60)


def test_status_four_byte_forms():
    st = decode_reply(0x80, Cmd.READ_STATUS, h("00 00 00 00 87 BC"))
    assert st.raw == 0 and not st.fault and not st.estop and not st.legacy
    st = decode_reply(0x80, Cmd.READ_STATUS, h("00 01 00 00 B0 8C"))
    assert st.flags == StatusFlag.M1_OVER_CURRENT_WARNING
    assert st.over_current and not st.fault and not st.estop
    assert encode_reply(0x80, Cmd.READ_STATUS, 0x00010000) == h("00 01 00 00 B0 8C")


def test_status_two_byte_form_explicit_and_auto():
    st = decode_reply(0x80, Cmd.READ_STATUS, h("00 04 04 B3"), status_form=2)
    assert st.legacy and st.estop and st.flags == LegacyStatusFlag.E_STOP
    dec = ReplyDecoder(0x80, Cmd.READ_STATUS, status_form=None)
    assert not dec.feed(h("00 04 04 B3"))
    assert dec.on_silence() and dec.value.estop and dec.value.legacy
    assert encode_reply_data(0x80, Cmd.READ_STATUS, h("00 04")) == h("00 04 04 B3")


def test_status_keeps_unknown_bits():
    st = decode_reply(0x80, Cmd.READ_STATUS, encode_reply(0x80, Cmd.READ_STATUS, 0x80000001))
    assert st.raw == 0x80000001 and st.estop and st.fault


def test_bad_crc_and_bad_ack_raise_typed_errors():
    bad = bytearray(h("00 00 30 39 FF FF FF FE CA 6A"))
    bad[-1] ^= 1
    with pytest.raises(CrcError):
        decode_reply(0x80, Cmd.READ_ENCODERS, bytes(bad))
    # The reply CRC covers the address the host sent: a reply from 0x81 fails at 0x80.
    with pytest.raises(CrcError):
        decode_reply(0x81, Cmd.READ_ENCODERS, h("00 00 30 39 FF FF FF FE CA 6A"))
    with pytest.raises(AckError):
        ReplyDecoder(0x80, Cmd.SPEED_M1M2).feed(b"\x00")


def test_decoder_reassembles_fragments_and_counts_stray_bytes():
    wire = h("00 00 30 39 FF FF FF FE CA 6A")
    dec = ReplyDecoder(0x80, Cmd.READ_ENCODERS)
    for i in range(len(wire) - 1):
        assert not dec.feed(wire[i : i + 1])
        assert dec.bytes_needed == len(wire) - i - 1
    assert dec.feed(wire[-1:] + b"\x99\x98")
    assert dec.value == Encoders(12345, -2) and dec.stray == 2


def test_bad_arguments_are_typed():
    with pytest.raises(InvalidArgument):
        encode_request(0x7F, Cmd.READ_ENCODERS)
    with pytest.raises(InvalidArgument):
        encode_request(0x80, Cmd.SPEED_M1, 2**31)
    with pytest.raises(InvalidArgument):
        encode_request(0x80, 200)
    with pytest.raises(InvalidArgument):
        encode_request(0x80, Cmd.READ_ENCODERS, 1)
    with pytest.raises(InvalidArgument):
        to_fixed(-1.0)


def test_idempotency():
    assert is_idempotent(Cmd.SPEED_M1M2, (1, 2))
    assert is_idempotent(Cmd.BUFFERED_SPEED_ACCEL_DIST_M1M2, (1, 2, 3, 4, 5, 1))
    assert not is_idempotent(Cmd.BUFFERED_SPEED_ACCEL_DIST_M1M2, (1, 2, 3, 4, 5, 0))
    assert not is_idempotent(Cmd.BUFFERED_SPEED_DIST_M1, (1, 2, 0))


def test_parser_reassembles_fragments_like_byte_wise_clients():
    wire = h("80 25 00 00 03 E8 FF FF FC 18 82 90")
    parser = RequestParser()
    got = []
    for i, b in enumerate(wire):
        got += parser.feed(bytes([b]), i * 0.001)
    assert [r.values for r in got] == [(1000, -1000)]


def test_parser_packet_timeout_discards_partial_packet():
    wire = h("80 25 00 00 03 E8 FF FF FC 18 82 90")
    parser = RequestParser(packet_timeout_s=0.010)
    assert parser.feed(wire[:5], 0.0) == []
    out = parser.feed(wire[5:] + h("80 4E"), 0.020)
    assert out[0] is Reject.GAP
    assert isinstance(out[-1], Request) and out[-1].cmd == Cmd.READ_ENCODERS
    assert parser.pending == 0


def test_parser_rejects_bad_crc_unknown_command_and_address():
    bad = bytearray(h("80 25 00 00 03 E8 FF FF FC 18 82 90"))
    bad[3] ^= 0x10
    parser = RequestParser()
    assert parser.feed(bytes(bad), 0.0) == [Reject.BAD_CRC]
    assert parser.feed(h("80 FE"), 0.0) == [Reject.UNKNOWN_COMMAND, Reject.BAD_ADDRESS]
    assert parser.feed(h("12 80 4F"), 0.0)[0] is Reject.BAD_ADDRESS
