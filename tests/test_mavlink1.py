"""A MAVLink 1 endpoint (`mavlink_version = 1`) for a device that reads nothing else.

A pymavlink MAVLink 1 client (its v1.0 dialect module, on a plain UDP socket so that every
received byte can be checked) beside an ordinary MAVLink 2 client (mavutil):

- every byte the MAVLink 1 client receives is a MAVLink 1 frame with a good CRC, in one
  contiguous sequence (no false link loss), carrying the vehicle's telemetry;
- its MAVLink 1 commands and parameter reads are answered in MAVLink 1, a command the
  dialect does not know included (the router's own COMMAND_ACK UNSUPPORTED), and a request
  for a message MAVLink 1 cannot carry is refused rather than promised;
- its frames reach the MAVLink 2 client as they were sent, while the MAVLink 2 client's
  frames are not forwarded to it and are counted in the gateway's statistics.
"""

import socket
import time

from pymavlink import mavutil
from pymavlink.dialects.v10 import development as v1dialect

from conftest import Gateway, free_port, gcs_heartbeat, pty_pair, recv

V1_SYSTEM = 200


def take_v1_frames(buf):
    """Takes the whole MAVLink 1 frames off the front of `buf` (a bytearray), leaving an
    incomplete one; fails on any byte that does not start one."""
    frames = []
    while len(buf) >= 2 and len(buf) >= 8 + buf[1]:
        assert buf[0] == 0xFE, f"not a MAVLink 1 frame: {bytes(buf[:12]).hex()}"
        n = 8 + buf[1]
        frames.append(bytes(buf[:n]))
        del buf[:n]
    assert not buf or buf[0] == 0xFE, f"not a MAVLink 1 frame: {bytes(buf[:12]).hex()}"
    return frames


class V1Client:
    """A MAVLink 1 ground station on a UDP socket."""

    def __init__(self, port):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.addr = ("127.0.0.1", port)
        self.mav = v1dialect.MAVLink(None, srcSystem=V1_SYSTEM, srcComponent=190)
        self.sequences = []

    def send(self, msg):
        buf = msg.pack(self.mav)
        assert buf[0] == 0xFE
        self.sock.sendto(buf, self.addr)

    def heartbeat(self):
        self.send(self.mav.heartbeat_encode(6, 8, 0, 0, 0))  # GCS, AUTOPILOT_INVALID

    def read(self, seconds, until=None):
        """Decodes (CRC checked) everything for `seconds`, or until `until(msg)`; returns
        the messages read in this call."""
        got = []
        deadline = time.time() + seconds
        while time.time() < deadline:
            try:
                data, _ = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            buf = bytearray(data)
            frames = take_v1_frames(buf)
            assert not buf, "a frame cut short"
            # Every frame of the datagram is read (and its sequence kept) before returning.
            done = False
            for frame in frames:
                msg = self.mav.decode(bytearray(frame))  # raises on a bad CRC
                self.sequences.append(frame[2])
                if not done:
                    got.append(msg)
                    done = until is not None and until(msg)
            if done:
                return got
        return got


def test_a_mavlink1_device_reads_and_commands_in_mavlink1_only(binaries, tmp_path):
    v1_port, v2_port = free_port(), free_port()
    g = Gateway(
        binaries["gateway"],
        tmp_path,
        endpoints=(
            f'[[mavlink.endpoints]]\nkind = "udp-server"\nbind = "127.0.0.1:{v1_port}"\n'
            "mavlink_version = 1\n\n"
            f'[[mavlink.endpoints]]\nkind = "udp-server"\nbind = "127.0.0.1:{v2_port}"\n'
        ),
    ).start()
    try:
        v2 = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{v2_port}", source_system=255, source_component=190, dialect="development"
        )
        gcs_heartbeat(v2)
        v1 = V1Client(v1_port)
        v1.heartbeat()

        # Telemetry: every byte MAVLink 1, CRCs good, one contiguous sequence.
        msgs = v1.read(3.0)
        types = {m.get_type() for m in msgs}
        for t in ["HEARTBEAT", "SYS_STATUS", "ATTITUDE", "GPS_RAW_INT", "GLOBAL_POSITION_INT",
                  "VFR_HUD", "RC_CHANNELS", "SERVO_OUTPUT_RAW", "SCALED_PRESSURE"]:
            assert t in types, (t, sorted(types))
        assert all((m.get_srcSystem(), m.get_srcComponent()) == (1, 1) for m in msgs)
        hb = next(m for m in msgs if m.get_type() == "HEARTBEAT")
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_GENERIC
        hb2 = recv(v2, "HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1)
        assert hb2 is not None and hb2.get_msgbuf()[0] == 0xFD
        assert (hb.base_mode, hb.custom_mode) == (hb2.base_mode, hb2.custom_mode)

        # A command in MAVLink 1, answered in MAVLink 1 (and the message it asks for).
        v1.send(v1.mav.command_long_encode(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0))  # REQUEST_MESSAGE AUTOPILOT_VERSION
        got = v1.read(3.0, until=lambda m: m.get_type() == "AUTOPILOT_VERSION")
        acks = [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == 512]
        assert acks and acks[0].result == mavutil.mavlink.MAV_RESULT_ACCEPTED, got
        assert got[-1].get_type() == "AUTOPILOT_VERSION"
        # A command number no dialect knows: the router's own UNSUPPORTED, in MAVLink 1.
        v1.send(v1.mav.command_long_encode(1, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0))
        got = v1.read(3.0, until=lambda m: m.get_type() == "COMMAND_ACK" and m.command == 31337)
        assert got and got[-1].get_type() == "COMMAND_ACK", got
        assert got[-1].result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED
        # A message MAVLink 1 cannot carry (CURRENT_MODE, 436) is refused, not promised.
        v1.send(v1.mav.command_long_encode(1, 1, 512, 0, 436, 0, 0, 0, 0, 0, 0))
        got = v1.read(3.0, until=lambda m: m.get_type() == "COMMAND_ACK" and m.command == 512)
        assert got and got[-1].result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED, got
        # A parameter read.
        v1.send(v1.mav.param_request_read_encode(1, 1, b"SR_EST_STAT_HZ", -1))
        got = v1.read(3.0, until=lambda m: m.get_type() == "PARAM_VALUE")
        assert got and got[-1].param_id == "SR_EST_STAT_HZ", got
        assert got[-1].param_value == 1.0

        # Its own frames reach the MAVLink 2 client as sent; the other way is left out.
        v1.heartbeat()
        fwd = recv(v2, "HEARTBEAT", cond=lambda m: m.get_srcSystem() == V1_SYSTEM)
        assert fwd is not None and fwd.get_msgbuf()[0] == 0xFE
        gcs_heartbeat(v2)
        v1.read(1.0)
        seqs = v1.sequences
        assert len(seqs) > 100
        gaps = [(a, b) for a, b in zip(seqs, seqs[1:]) if b != (a + 1) % 256]
        assert not gaps, gaps[:5]
    finally:
        log = g.stop()
    counted = [
        line for line in log.splitlines()
        if f"127.0.0.1:{v1_port}" in line and "forwarded MAVLink 2 frames left out" in line
    ]
    assert counted, log[-3000:]


def test_a_mavlink1_radio_carries_unsigned_mavlink1_and_refuses_its_unsigned_commands(binaries, tmp_path):
    """A 57600-baud radio (the serial endpoint's byte budget and finaliser) with
    `mavlink_version = 1` on a gateway that holds a signing key: the radio carries only
    MAVLink 1 frames, contiguous and unsigned (MAVLink 1 cannot be signed); the default
    `signing = "require"` of a serial endpoint still refuses the MAVLink 1 device's unsigned
    PARAM_SET, so a MAVLink 1 device there reads but does not command."""
    import os
    import shutil

    import pytest

    if shutil.which("socat") is None:
        pytest.skip("socat not installed")
    socat, a, b = pty_pair(tmp_path, "radio")
    key_file = tmp_path / "signing.key"
    key_file.write_text(bytes(range(1, 33)).hex() + "\n")
    g = None
    try:
        fd = os.open(str(b), os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        g = Gateway(
            binaries["gateway"],
            tmp_path,
            extra_toml=f'[mavlink.signing]\nkey_file = "{key_file}"\n',
            endpoints=f'[[mavlink.endpoints]]\nkind = "serial"\npath = "{a}"\nbaud = 57600\nmavlink_version = 1\n',
        ).start()
        mav = v1dialect.MAVLink(None, srcSystem=V1_SYSTEM, srcComponent=190)
        buf = bytearray()
        msgs, sequences = [], []

        def read(seconds, until=None):
            deadline = time.time() + seconds
            while time.time() < deadline:
                try:
                    buf.extend(os.read(fd, 4096))
                except BlockingIOError:
                    time.sleep(0.01)
                found = None
                for frame in take_v1_frames(buf):
                    msg = mav.decode(bytearray(frame))  # raises on a bad CRC
                    msgs.append(msg)
                    if msg.get_srcSystem() == 1:
                        sequences.append(frame[2])
                    if found is None and until is not None and until(msg):
                        found = msg
                if found is not None:
                    return found
            return None

        def send(msg):
            os.write(fd, msg.pack(mav))

        send(mav.heartbeat_encode(6, 8, 0, 0, 0))
        read(3.0)
        types = {m.get_type() for m in msgs}
        for t in ["HEARTBEAT", "SYS_STATUS", "ATTITUDE", "GPS_RAW_INT", "VFR_HUD"]:
            assert t in types, (t, sorted(types))
        # A read is answered; the unsigned write is refused and changes nothing.
        send(mav.param_request_read_encode(1, 1, b"SR_EST_STAT_HZ", -1))
        p = read(3.0, until=lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SR_EST_STAT_HZ")
        assert p is not None and p.param_value == 1.0
        send(mav.param_set_encode(1, 1, b"SR_EST_STAT_HZ", 4.0, 9))
        changed = read(2.0, until=lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SR_EST_STAT_HZ")
        assert changed is None, "an unsigned PARAM_SET was answered"
        send(mav.param_request_read_encode(1, 1, b"SR_EST_STAT_HZ", -1))
        p = read(3.0, until=lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "SR_EST_STAT_HZ")
        assert p is not None and p.param_value == 1.0, "the refused PARAM_SET changed the parameter"
        assert len(sequences) > 50
        gaps = [(x, y) for x, y in zip(sequences, sequences[1:]) if y != (x + 1) % 256]
        assert not gaps, gaps[:5]
        os.close(fd)
    finally:
        log = g.stop() if g is not None else ""
        socat.terminate()
        socat.wait(timeout=5)
    assert "1 refused by signing" in log, log[-3000:]
