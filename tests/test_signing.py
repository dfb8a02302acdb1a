"""MAVLink 2 signing per endpoint (issue 6 §6), with pymavlink's own signing (`setup_signing`).

- On an endpoint with `signing = "require"`: the vehicle's messages arrive signed; signed
  commands are obeyed; unsigned commands (PARAM_SET, COMMAND_LONG arm, MISSION_COUNT) are refused
  and change nothing; unsigned heartbeats and RADIO_STATUS still pass; a captured signed packet
  replayed later is refused.
- SETUP_SIGNING is accepted only over an endpoint marked `secure`, writes the key file and never
  logs the key; timestamps are persisted and a restarted gateway continues after them.
"""

import socket
import struct
import time

from pymavlink import mavutil

from conftest import Gateway, free_port, gcs_heartbeat, recv, require_signing

mavutil.set_dialect("development")
ML = mavutil.mavlink

KEY = bytes(range(1, 33))


def sig_timestamp(msg):
    """The signature timestamp of a received signed message (10 us units since 2015)."""
    buf = msg.get_msgbuf()
    low, high = struct.unpack("<IH", bytes(buf[-12:-6]))
    return low + (high << 32)


def start(binaries, tmp_path, key_file, udp_port, tcp_port, write_key=True):
    if write_key:
        key_file.write_text(KEY.hex() + "\n")
    return Gateway(
        binaries["gateway"],
        tmp_path,
        extra_toml=f'[mavlink.signing]\nkey_file = "{key_file}"\n',
        endpoints=(
            f'[[mavlink.endpoints]]\nkind = "udp-server"\nbind = "127.0.0.1:{udp_port}"\nsigning = "require"\n\n'
            f'[[mavlink.endpoints]]\nkind = "tcp-server"\nbind = "127.0.0.1:{tcp_port}"\nsecure = true\n'
        ),
    ).start()


def udp(port, sysid, key=None):
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=190, dialect="development")
    if key is not None:
        m.setup_signing(key, sign_outgoing=True)
    gcs_heartbeat(m)
    return m


def tcp(port, sysid):
    m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=sysid, source_component=190, dialect="development")
    gcs_heartbeat(m)
    return m


def param(m, name, timeout=3.0):
    m.mav.param_request_read_send(1, 1, name.encode(), -1)
    return recv(m, "PARAM_VALUE", timeout=timeout, cond=lambda p: p.param_id == name)


def armed(m):
    hb = recv(m, "HEARTBEAT", timeout=3, cond=lambda h: h.get_srcSystem() == 1)
    assert hb is not None
    return bool(hb.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED)


def test_require_signing_obeys_signed_refuses_unsigned_and_replays(binaries, tmp_path):
    udp_port, tcp_port = free_port(), free_port(socket.SOCK_STREAM)
    g = start(binaries, tmp_path, tmp_path / "signing.key", udp_port, tcp_port)
    try:
        a = udp(udp_port, 255, KEY)  # signed ground station
        b = udp(udp_port, 253)  # unsigned intruder on the same endpoint
        c = tcp(tcp_port, 252)  # observer on an endpoint without signing

        # The vehicle's messages arrive signed (pymavlink verified them with the key).
        hb = recv(a, "HEARTBEAT", timeout=5, cond=lambda h: h.get_srcSystem() == 1)
        assert hb is not None and hb.get_signed()

        # Signed commands are obeyed.
        a.mav.param_set_send(1, 1, b"ACT1_MIN", 1111.0, ML.MAV_PARAM_TYPE_REAL32)
        echo = recv(a, "PARAM_VALUE", cond=lambda p: p.param_id == "ACT1_MIN")
        assert echo is not None and echo.param_value == 1111.0
        a.mav.command_long_send(1, 1, ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = recv(a, "COMMAND_ACK", cond=lambda x: x.command == ML.MAV_CMD_COMPONENT_ARM_DISARM)
        assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED
        assert armed(a)
        # (In flight a disarm takes the force code, param2 21196.)
        a.mav.command_long_send(1, 1, ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
        ack = recv(a, "COMMAND_ACK", cond=lambda x: x.command == ML.MAV_CMD_COMPONENT_ARM_DISARM)
        assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED
        assert not armed(a)

        # Unsigned commands are refused: no answer, nothing changes (parameters, arming,
        # missions, actuator outputs).
        servo_before = recv(a, "SERVO_OUTPUT_RAW", timeout=3)
        assert servo_before is not None
        b.mav.command_long_send(1, 1, ML.MAV_CMD_DO_SET_SERVO, 0, 1, 1900, 0, 0, 0, 0, 0)
        b.mav.param_set_send(1, 1, b"ACT1_MIN", 1500.0, ML.MAV_PARAM_TYPE_REAL32)
        b.mav.command_long_send(1, 1, ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        b.mav.mission_count_send(1, 1, 3, ML.MAV_MISSION_TYPE_MISSION)
        assert recv(b, ["COMMAND_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST"], timeout=1.5) is None
        assert param(a, "ACT1_MIN").param_value == 1111.0
        assert not armed(a)
        a.mav.mission_request_list_send(1, 1, ML.MAV_MISSION_TYPE_MISSION)
        count = recv(a, "MISSION_COUNT")
        assert count is not None and count.count == 0
        servo_after = recv(a, "SERVO_OUTPUT_RAW", timeout=3)
        assert servo_after is not None and servo_after.servo1_raw == servo_before.servo1_raw

        # Unsigned non-commands still pass: B's heartbeat and a radio's RADIO_STATUS reach C.
        gcs_heartbeat(b)
        assert recv(c, "HEARTBEAT", timeout=3, cond=lambda h: h.get_srcSystem() == 253) is not None
        radio = ML.MAVLink(None, srcSystem=51, srcComponent=68)
        b.write(radio.radio_status_encode(200, 190, 90, 20, 18, 0, 0).pack(radio))
        assert recv(c, "RADIO_STATUS", timeout=3, cond=lambda r: r.get_srcSystem() == 51) is not None

        # A captured signed packet, replayed later, is refused.
        captured = a.mav.param_set_encode(1, 1, b"ACT1_MIN", 1200.0, ML.MAV_PARAM_TYPE_REAL32)
        a.mav.send(captured)
        raw = bytes(captured.get_msgbuf())
        assert raw[0] == 0xFD and raw[2] & 0x01, "pymavlink did not sign the captured packet"
        assert recv(a, "PARAM_VALUE", cond=lambda p: p.param_id == "ACT1_MIN" and p.param_value == 1200.0)
        a.mav.param_set_send(1, 1, b"ACT1_MIN", 1300.0, ML.MAV_PARAM_TYPE_REAL32)
        assert recv(a, "PARAM_VALUE", cond=lambda p: p.param_id == "ACT1_MIN" and p.param_value == 1300.0)
        time.sleep(0.5)
        a.write(raw)  # the very same bytes, from the same peer
        b.write(raw)  # and from another one
        assert recv(a, "PARAM_VALUE", timeout=1.5, cond=lambda p: p.param_value == 1200.0) is None
        assert param(a, "ACT1_MIN").param_value == 1300.0
    finally:
        log = g.stop()
    assert "refused: unsigned command" in log
    assert "refused: replayed signed packet" in log
    assert KEY.hex() not in log


def test_setup_signing_only_over_secure_and_timestamps_persist(binaries, tmp_path):
    udp_port, tcp_port = free_port(), free_port(socket.SOCK_STREAM)
    key_file = tmp_path / "new.key"
    ts_file = tmp_path / "new.key.timestamp"
    g = start(binaries, tmp_path, key_file, udp_port, tcp_port, write_key=False)
    try:
        m = udp(udp_port, 255)
        # No key yet: nothing is required.
        m.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        assert recv(m, "COMMAND_ACK", cond=lambda x: x.command == ML.MAV_CMD_REQUEST_MESSAGE) is not None
        # SETUP_SIGNING over the insecure UDP endpoint: ignored.
        t0 = int((time.time() - 1420070400) * 1e5)
        m.mav.setup_signing_send(1, 1, list(KEY), t0)
        time.sleep(0.5)
        assert not key_file.exists()
        m.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        assert recv(m, "COMMAND_ACK", cond=lambda x: x.command == ML.MAV_CMD_REQUEST_MESSAGE) is not None
        # Over the secure TCP endpoint: installed and saved.
        t = tcp(tcp_port, 250)
        t.mav.setup_signing_send(1, 1, list(KEY), t0)
        deadline = time.time() + 3
        while not key_file.exists() and time.time() < deadline:
            time.sleep(0.05)
        assert key_file.read_text().strip() == KEY.hex()
        # Now the UDP endpoint requires signing.
        m.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        assert recv(m, "COMMAND_ACK", timeout=1.5, cond=lambda x: x.command == ML.MAV_CMD_REQUEST_MESSAGE) is None
        s = udp(udp_port, 254, KEY)
        s.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        ack = recv(s, "COMMAND_ACK", cond=lambda x: x.command == ML.MAV_CMD_REQUEST_MESSAGE)
        assert ack is not None and ack.get_signed()
        last = max(sig_timestamp(recv(s, "HEARTBEAT", timeout=3, cond=lambda h: h.get_srcSystem() == 1)), sig_timestamp(ack))
        assert last >= t0
    finally:
        log = g.stop()
    assert "signing key installed" in log
    assert "SETUP_SIGNING over an endpoint not marked secure" in log
    assert KEY.hex() not in log
    # Nor in the tlog, which any client can download over MAVLink (tests/test_logs.py): the
    # SETUP_SIGNING frames, even the refused one, were not recorded.
    tlogs = list(g.tlog_dir.glob("*.tlog"))
    assert tlogs
    for path in tlogs:
        assert KEY not in path.read_bytes(), path
        mlog = mavutil.mavlink_connection(str(path), dialect="development")
        while (msg := mlog.recv_match()) is not None:
            assert msg.get_type() != "SETUP_SIGNING", path
    stored = int(ts_file.read_text().strip())
    assert stored >= last
    # A day ahead of the clock (a clock that went back while the gateway was off): the stored
    # value, not the clock, is what the restarted gateway must continue from.
    stored += 86400 * 100_000
    ts_file.write_text(f"{stored}\n")

    # A restart loads the key and continues after the stored timestamp.
    udp2 = free_port()
    g2 = start(binaries, tmp_path, key_file, udp2, free_port(socket.SOCK_STREAM), write_key=False)
    try:
        s2 = udp(udp2, 254, KEY)
        hb = recv(s2, "HEARTBEAT", timeout=5, cond=lambda h: h.get_srcSystem() == 1)
        assert hb is not None and hb.get_signed()
        assert sig_timestamp(hb) > stored
    finally:
        g2.stop()


def test_radio_requires_signing_by_default_once_a_key_is_configured(binaries, tmp_path):
    import shutil
    import subprocess

    import pytest

    if shutil.which("socat") is None:
        pytest.skip("socat not installed")
    a, b = tmp_path / "radio-a", tmp_path / "radio-b"
    sock = subprocess.Popen(["socat", f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"], stderr=subprocess.DEVNULL)
    deadline = time.time() + 5
    while not (a.exists() and b.exists()):
        assert time.time() < deadline
        time.sleep(0.05)
    key_file = tmp_path / "signing.key"
    key_file.write_bytes(KEY)  # the raw 32-byte form
    g = Gateway(
        binaries["gateway"],
        tmp_path,
        extra_toml=f'[mavlink.signing]\nkey_file = "{key_file}"\n',
        endpoints=f'[[mavlink.endpoints]]\nkind = "serial"\npath = "{a}"\nbaud = 57600\n',
    ).start()
    try:
        m = mavutil.mavlink_connection(str(b), baud=57600, source_system=255, dialect="development")
        gcs_heartbeat(m)
        hb = recv(m, "HEARTBEAT", timeout=5, cond=lambda h: h.get_srcSystem() == 1)
        assert hb is not None and hb.get_signed() is False  # pymavlink without a key does not check
        assert bytes(hb.get_msgbuf())[2] & 0x01, "the radio's frames are signed"
        m.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        assert recv(m, "COMMAND_ACK", timeout=2, cond=lambda x: x.command == ML.MAV_CMD_REQUEST_MESSAGE) is None
        m.setup_signing(KEY, sign_outgoing=True)
        m.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        ack = recv(m, "COMMAND_ACK", timeout=3, cond=lambda x: x.command == ML.MAV_CMD_REQUEST_MESSAGE)
        assert ack is not None and ack.get_signed()
    finally:
        log = g.stop()
        sock.terminate()
        sock.wait(timeout=5)
    assert "refused: unsigned command" in log


def test_signing_timestamps_move_up_to_the_gps_time(binaries, tmp_path):
    """A companion whose clock is behind (no real-time clock after a power cut) signs with the
    GPS time once the head has a 3-D fix: the spec's max of stored value, clock and GPS time.
    The simulated head's GPS says 2033; this machine's clock is years behind that."""
    from test_selector import ScenarioGateway

    gps_start_unix_s = 2_000_000_000
    extra_toml, endpoints, port = require_signing(tmp_path, KEY)
    g = ScenarioGateway(
        binaries["gateway"],
        tmp_path,
        f'flight = "circuit"\nseed = 3\nutc_start_unix_s = {gps_start_unix_s}\n',
        extra_toml=extra_toml,
        endpoints=endpoints,
    ).start()
    try:
        a = udp(port, 255, KEY)
        gps_ts = (gps_start_unix_s - 1_420_070_400) * 100_000  # 10 us units since 2015
        fix = recv(a, "GPS_RAW_INT", timeout=15, cond=lambda m: m.fix_type >= 3)
        assert fix is not None, "no 3-D fix"
        hb = recv(a, "HEARTBEAT", timeout=3, cond=lambda h: h.get_srcSystem() == 1)
        assert hb is not None
        assert sig_timestamp(hb) >= gps_ts, f"{sig_timestamp(hb)} < GPS {gps_ts}"
        assert "signing timestamp moved up to the GPS time" in g.read_log()
    finally:
        g.stop()


def test_a_key_in_force_is_replaced_only_by_a_setup_signing_signed_with_it(binaries, tmp_path):
    """A secure endpoint that requires signing (a wired link with `signing = "require"`): an
    unsigned SETUP_SIGNING, which anyone on that cable could send, leaves the key alone; one
    signed with the key in force installs the new key."""
    key_file = tmp_path / "wired.key"
    key_file.write_text(KEY.hex() + "\n")
    tcp_port = free_port(socket.SOCK_STREAM)
    g = Gateway(
        binaries["gateway"],
        tmp_path,
        extra_toml=f'[mavlink.signing]\nkey_file = "{key_file}"\n',
        endpoints=(
            f'[[mavlink.endpoints]]\nkind = "tcp-server"\nbind = "127.0.0.1:{tcp_port}"\n'
            'secure = true\nsigning = "require"\n'
        ),
    ).start()
    new_key = bytes(range(100, 132))
    try:
        t0 = int((time.time() - 1420070400) * 1e5)
        plain = tcp(tcp_port, 250)
        plain.mav.setup_signing_send(1, 1, list(new_key), t0)
        time.sleep(1.0)
        assert key_file.read_text().strip() == KEY.hex()
        signer = tcp(tcp_port, 251)
        signer.setup_signing(KEY, sign_outgoing=True)
        gcs_heartbeat(signer)
        signer.mav.setup_signing_send(1, 1, list(new_key), t0)
        deadline = time.time() + 3
        while key_file.read_text().strip() != new_key.hex() and time.time() < deadline:
            time.sleep(0.05)
        assert key_file.read_text().strip() == new_key.hex()
        # The new key is in force: its signatures are obeyed.
        s = tcp(tcp_port, 252)
        s.setup_signing(new_key, sign_outgoing=True)
        s.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        ack = recv(s, "COMMAND_ACK", cond=lambda x: x.command == ML.MAV_CMD_REQUEST_MESSAGE)
        assert ack is not None and ack.get_signed()
    finally:
        log = g.stop()
    assert new_key.hex() not in log and KEY.hex() not in log


def test_a_log_download_needs_a_signature_where_commands_do(binaries, tmp_path):
    """On a `signing = "require"` endpoint the log list is a read (unsigned is answered), but
    a download takes 40 % of a radio for minutes: an unsigned LOG_REQUEST_DATA is refused,
    a signed one served."""
    udp_port = free_port()
    g = start(binaries, tmp_path, tmp_path / "k.key", udp_port, free_port(socket.SOCK_STREAM))
    try:
        time.sleep(1.5)  # this session's tlog has its first bytes on disk
        m = udp(udp_port, 255)
        m.mav.log_request_list_send(1, 1, 0, 0xFFFF)
        entry = recv(m, "LOG_ENTRY")
        assert entry is not None and entry.num_logs == 1 and entry.size > 0
        m.mav.log_request_data_send(1, 1, 0, 0, 0xFFFFFFFF)
        assert recv(m, "LOG_DATA", timeout=1.5) is None
        s = udp(udp_port, 254, KEY)
        s.mav.log_request_data_send(1, 1, 0, 0, 0xFFFFFFFF)
        d = recv(s, "LOG_DATA")
        assert d is not None and d.ofs == 0 and d.get_signed()
    finally:
        log = g.stop()
    assert "refused" in log, log

