"""The gateway as a MAVLink vehicle, through real sockets, against the release binary."""

import math
import socket
import time

from pymavlink import mavutil

from conftest import gcs_heartbeat, recv

ML = mavutil.mavlink


def rate_hz(m, msg_type, seconds):
    """Messages of `msg_type` per second over `seconds`, from arrival times."""
    times = []
    deadline = time.time() + seconds
    while time.time() < deadline:
        msg = m.recv_match(type=msg_type, blocking=True, timeout=0.2)
        if msg is not None:
            times.append(time.time())
    assert len(times) >= 3, f"{msg_type}: only {len(times)} in {seconds} s"
    return (len(times) - 1) / (times[-1] - times[0])


def rates_hz(m, seconds):
    """Per-type rates of everything received over `seconds` (BATTERY_STATUS per battery id,
    as BATTERY_STATUS0, BATTERY_STATUS1)."""
    times = {}
    deadline = time.time() + seconds
    while time.time() < deadline:
        msg = m.recv_match(blocking=True, timeout=0.2)
        if msg is not None and msg.get_type() != "BAD_DATA":
            key = msg.get_type()
            if key == "BATTERY_STATUS":
                key += str(msg.id)
            times.setdefault(key, []).append(time.time())
    return {
        k: (len(v) - 1) / (v[-1] - v[0]) for k, v in times.items() if len(v) >= 3 and v[-1] > v[0]
    }


def test_heartbeat_fields(gateway):
    g = gateway()
    m = g.udp_client()
    hb = recv(m, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1)
    assert hb is not None
    assert hb.get_srcComponent() == 1
    assert hb.type == ML.MAV_TYPE_FIXED_WING
    assert hb.autopilot == ML.MAV_AUTOPILOT_GENERIC
    assert hb.base_mode & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode in (0, 10)  # ArduPlane MANUAL / AUTO
    assert hb.get_msgbuf()[0] == 0xFD, "not MAVLink 2"
    # About 1 Hz.
    assert 0.9 <= rate_hz(m, "HEARTBEAT", 4.5) <= 1.1


def test_every_stream_at_its_rate_and_set_message_interval(gateway):
    g = gateway()
    m = g.udp_client()
    assert recv(m, "HEARTBEAT") is not None
    expected = {
        "ATTITUDE": 50.0,
        "ATTITUDE_QUATERNION": 10.0,
        "GPS_RAW_INT": 5.0,
        "GLOBAL_POSITION_INT": 5.0,
        "RC_CHANNELS": 5.0,
        "SERVO_OUTPUT_RAW": 5.0,
        "ACTUATOR_OUTPUT_STATUS": 5.0,
        "SCALED_IMU": 10.0,
        "RAW_IMU": 10.0,
        "HIGHRES_IMU": 5.0,
        "SCALED_PRESSURE": 5.0,
        "VIBRATION": 2.0,
        "ESTIMATOR_STATUS": 1.0,
        "VFR_HUD": 10.0,
        "SYS_STATUS": 1.0,
        "BATTERY_STATUS0": 1.0,
        "BATTERY_STATUS1": 1.0,
        "SYSTEM_TIME": 1.0,
        "EXTENDED_SYS_STATE": 1.0,
    }
    measured = rates_hz(m, 8.0)
    for name, want in expected.items():
        assert name in measured, f"{name} missing; got {sorted(measured)}"
        assert abs(measured[name] - want) <= 0.1 * want, f"{name}: {measured[name]:.2f} Hz, want {want}"

    # 10 Hz ATTITUDE on this link only.
    other = g.tcp_client()
    m.mav.command_long_send(1, 1, ML.MAV_CMD_SET_MESSAGE_INTERVAL, 0, ML.MAVLINK_MSG_ID_ATTITUDE, 100_000, 0, 0, 0, 0, 0)
    ack = recv(m, "COMMAND_ACK", cond=lambda a: a.command == ML.MAV_CMD_SET_MESSAGE_INTERVAL)
    assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED
    assert abs(rate_hz(m, "ATTITUDE", 4.0) - 10.0) <= 1.0
    # The other client still gets 50 Hz (after reading what queued while it was not looking).
    rates_hz(other, 1.0)
    assert abs(rate_hz(other, "ATTITUDE", 3.0) - 50.0) <= 5.0


def fetch_params(m, timeout=10.0):
    m.mav.param_request_list_send(1, 0)
    got = {}
    count = None
    deadline = time.time() + timeout
    while time.time() < deadline and (count is None or len(got) < count):
        p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if p is None:
            continue
        count = p.param_count
        got[p.param_index] = p
    return count, got


def test_param_list_set_and_restart(gateway, tmp_path):
    params = tmp_path / "params.txt"
    extra = f'[vehicle]\nparams_path = "{params}"\n'
    g = gateway(extra_toml=extra)
    m = g.udp_client()
    count, got = fetch_params(m)
    assert count and count > 10
    assert sorted(got) == list(range(count)), "gaps in the parameter list"
    assert all(p.param_type == ML.MAV_PARAM_TYPE_REAL32 for p in got.values())
    names = {p.param_id: p for p in got.values()}
    assert "ACT1_MIN" in names
    m.mav.param_set_send(1, 1, b"ACT1_MIN", 1111.0, ML.MAV_PARAM_TYPE_REAL32)
    echo = recv(m, "PARAM_VALUE", cond=lambda p: p.param_id == "ACT1_MIN")
    assert echo is not None and echo.param_value == 1111.0
    # What cannot be read or set is answered with PARAM_ERROR, not silence.
    m.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    err = recv(m, "PARAM_ERROR")
    assert err is not None and err.param_id == "NO_SUCH_PARAM", err
    assert err.error == ML.MAV_PARAM_ERROR_DOES_NOT_EXIST, err
    m.mav.param_set_send(1, 1, b"ACT1_MIN", 9999.0, ML.MAV_PARAM_TYPE_REAL32)
    seen = {}
    deadline = time.time() + 3.0
    while time.time() < deadline and len(seen) < 2:
        x = recv(m, ["PARAM_ERROR", "STATUSTEXT"], timeout=0.5)
        if x is not None and (x.get_type() == "PARAM_ERROR" or x.text.startswith("ACT1_MIN not set")):
            seen[x.get_type()] = x
    assert seen["PARAM_ERROR"].error == ML.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE, seen
    assert "outside [800, 2200]" in seen["STATUSTEXT"].text, seen
    g.stop()

    g2 = gateway(extra_toml=extra)
    m2 = g2.udp_client()
    m2.mav.param_request_read_send(1, 1, b"ACT1_MIN", -1)
    again = recv(m2, "PARAM_VALUE", cond=lambda p: p.param_id == "ACT1_MIN")
    assert again is not None and again.param_value == 1111.0


def test_ack_for_every_command_and_unsupported(gateway):
    g = gateway()
    m = g.udp_client()
    # REQUEST_MESSAGE(ATTITUDE) is FAILED until the head's first frame: wait for it.
    assert recv(m, "ATTITUDE", timeout=5.0) is not None
    commands = [
        (ML.MAV_CMD_REQUEST_MESSAGE, [ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0]),
        (ML.MAV_CMD_REQUEST_MESSAGE, [ML.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0]),
        (ML.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, [1, 0, 0, 0, 0, 0, 0]),
        (ML.MAV_CMD_SET_MESSAGE_INTERVAL, [ML.MAVLINK_MSG_ID_VFR_HUD, 200_000, 0, 0, 0, 0, 0]),
        (ML.MAV_CMD_GET_HOME_POSITION, [0] * 7),
        (ML.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0]),
        # The simulated aircraft flies: a disarm takes the force code (param2 21196).
        (ML.MAV_CMD_COMPONENT_ARM_DISARM, [0, 21196, 0, 0, 0, 0, 0]),
        (31337, [0] * 7),
    ]
    for cmd, p in commands:
        t0 = time.time()
        m.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = recv(m, "COMMAND_ACK", timeout=2.0, cond=lambda a: a.command == cmd)
        assert ack is not None, f"no ACK for {cmd}"
        assert time.time() - t0 < 0.5
        assert ack.get_srcComponent() == 1
        if cmd == 31337:
            assert ack.result == ML.MAV_RESULT_UNSUPPORTED
        elif cmd != ML.MAV_CMD_GET_HOME_POSITION:
            assert ack.result == ML.MAV_RESULT_ACCEPTED, (cmd, ack.result)
    # COMMAND_INT too.
    m.mav.command_int_send(1, 1, 0, 31338, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = recv(m, "COMMAND_ACK", cond=lambda a: a.command == 31338)
    assert ack is not None and ack.result == ML.MAV_RESULT_UNSUPPORTED
    # The AUTOPILOT_VERSION requested above advertises MAVLink 2 and the *_INT protocols.
    m.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    v = recv(m, "AUTOPILOT_VERSION")
    assert v is not None
    for bit in (ML.MAV_PROTOCOL_CAPABILITY_MAVLINK2, ML.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                ML.MAV_PROTOCOL_CAPABILITY_COMMAND_INT, ML.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT):
        assert v.capabilities & bit, bit


def test_set_home_reaches_every_client(gateway):
    """MAV_CMD_DO_SET_HOME (QGroundControl's "Set Home Here", MAVProxy's map "Set Home") from one
    client: the other one gets the new HOME_POSITION and the text, and its
    GLOBAL_POSITION_INT relative altitude moves with it."""
    g = gateway()
    a, b = g.udp_client(), g.tcp_client(254, 191)
    first = recv(b, "HOME_POSITION", timeout=10.0)
    assert first is not None
    before = recv(b, "GLOBAL_POSITION_INT", cond=lambda p: p.lat != 0)
    alt_home_m = first.altitude / 1000 - 50.0  # 50 m below the first home
    a.mav.command_long_send(1, 1, ML.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 38.75, -9.125, alt_home_m)
    ack = recv(a, "COMMAND_ACK", cond=lambda x: x.command == ML.MAV_CMD_DO_SET_HOME)
    assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED
    home = recv(b, "HOME_POSITION", cond=lambda h: h.latitude == 387_500_000)
    assert home is not None and home.longitude == -91_250_000
    assert abs(home.altitude / 1000 - alt_home_m) < 0.01
    text = recv(b, "STATUSTEXT", cond=lambda t: t.text.startswith("Home set: 38.750000 -9.125000"))
    assert text is not None
    after = recv(b, "GLOBAL_POSITION_INT", cond=lambda p: p.lat != 0)
    # The aircraft climbs or sinks a little between the two samples: well under 50 m.
    rise = (after.relative_alt - before.relative_alt) / 1000 - (after.alt - before.alt) / 1000
    assert abs(rise - 50.0) < 1.0, (before, after)


def test_mission_upload_download_clear(gateway):
    g = gateway()
    m = g.udp_client()
    items = [(38.70 + i * 0.001, -9.10 - i * 0.001, 100.0 + i) for i in range(3)]
    m.mav.mission_count_send(1, 1, len(items), ML.MAV_MISSION_TYPE_MISSION)
    for _ in items:
        req = recv(m, ["MISSION_REQUEST_INT", "MISSION_REQUEST"])
        assert req is not None, "no MISSION_REQUEST_INT"
        lat, lon, alt = items[req.seq]
        m.mav.mission_item_int_send(
            1, 1, req.seq, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, ML.MAV_CMD_NAV_WAYPOINT,
            0, 1, 0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), alt, ML.MAV_MISSION_TYPE_MISSION,
        )
    ack = recv(m, "MISSION_ACK")
    assert ack is not None and ack.type == ML.MAV_MISSION_ACCEPTED

    m.mav.mission_request_list_send(1, 1, ML.MAV_MISSION_TYPE_MISSION)
    count = recv(m, "MISSION_COUNT")
    assert count is not None and count.count == len(items)
    for seq in range(len(items)):
        m.mav.mission_request_int_send(1, 1, seq, ML.MAV_MISSION_TYPE_MISSION)
        it = recv(m, "MISSION_ITEM_INT", cond=lambda x: x.seq == seq)
        assert it is not None
        assert it.x == int(items[seq][0] * 1e7) and it.y == int(items[seq][1] * 1e7)
        assert abs(it.z - items[seq][2]) < 1e-3
    m.mav.mission_ack_send(1, 1, ML.MAV_MISSION_ACCEPTED, ML.MAV_MISSION_TYPE_MISSION)
    # A legacy script's download (pymavlink's waypoint_request_send, MISSION_REQUEST) gets the
    # legacy answer, a float MISSION_ITEM.
    m.waypoint_request_send(1)
    it = recv(m, "MISSION_ITEM", cond=lambda x: x.seq == 1)
    assert it is not None, "no MISSION_ITEM for a MISSION_REQUEST"
    assert abs(it.x - items[1][0]) < 1e-5 and abs(it.y - items[1][1]) < 1e-5, it

    m.mav.mission_clear_all_send(1, 1, ML.MAV_MISSION_TYPE_MISSION)
    ack = recv(m, "MISSION_ACK")
    assert ack is not None and ack.type == ML.MAV_MISSION_ACCEPTED
    m.mav.mission_request_list_send(1, 1, ML.MAV_MISSION_TYPE_MISSION)
    count = recv(m, "MISSION_COUNT")
    assert count is not None and count.count == 0


def test_an_old_script_that_waits_for_mission_request_uploads(gateway):
    """An uploader written for the legacy protocol (DroneKit, early pymavlink examples) waits
    for MISSION_REQUEST, ignores MISSION_REQUEST_INT and answers with float MISSION_ITEMs.
    After one item timeout the vehicle asks it that way; its next upload is asked for so from
    the first request."""
    g = gateway()
    m = g.udp_client()
    assert recv(m, "HEARTBEAT") is not None
    items = [(38.70 + i * 0.001, -9.10, 100.0 + i) for i in range(3)]

    def legacy_upload():
        requests = []
        m.mav.mission_count_send(1, 1, len(items))
        while True:
            req = recv(m, ["MISSION_REQUEST", "MISSION_REQUEST_INT"], timeout=6.0)
            assert req is not None, f"no request after {requests}"
            requests.append((req.get_type(), req.seq))
            if req.get_type() != "MISSION_REQUEST":
                continue  # this script does not know the INT form
            lat, lon, alt = items[req.seq]
            m.mav.mission_item_send(
                1, 1, req.seq, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT, ML.MAV_CMD_NAV_WAYPOINT,
                0, 1, 0, 0, 0, 0, lat, lon, alt,
            )
            if req.seq == len(items) - 1:
                break
        ack = recv(m, "MISSION_ACK")
        assert ack is not None and ack.type == ML.MAV_MISSION_ACCEPTED, ack
        return requests

    first = legacy_upload()
    assert first[0] == ("MISSION_REQUEST_INT", 0), first
    assert [r for r in first if r[0] == "MISSION_REQUEST"] == [("MISSION_REQUEST", s) for s in range(3)], first
    second = legacy_upload()
    assert second == [("MISSION_REQUEST", s) for s in range(3)], second
    # Stored as sent (the float degrees to 1e-7 integers).
    m.mav.mission_request_list_send(1, 1, ML.MAV_MISSION_TYPE_MISSION)
    count = recv(m, "MISSION_COUNT")
    assert count is not None and count.count == len(items)
    m.mav.mission_request_int_send(1, 1, 2, ML.MAV_MISSION_TYPE_MISSION)
    it = recv(m, "MISSION_ITEM_INT", cond=lambda x: x.seq == 2)
    assert it is not None and abs(it.x - items[2][0] * 1e7) < 50 and abs(it.z - items[2][2]) < 1e-3, it


def test_mission_item_with_an_unknown_command_ends_the_upload_at_once(gateway):
    """A mission item whose command number the gateway's dialect does not know cannot be
    stored: MISSION_ACK UNSUPPORTED at once (as ArduPilot answers), not the same request again
    until the ground station gives up. The stored mission is unchanged."""
    g = gateway()
    m = g.udp_client()
    # A stored mission of one waypoint first.
    m.mav.mission_count_send(1, 1, 1, ML.MAV_MISSION_TYPE_MISSION)
    req = recv(m, ["MISSION_REQUEST_INT", "MISSION_REQUEST"])
    assert req is not None and req.seq == 0
    m.mav.mission_item_int_send(
        1, 1, 0, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, ML.MAV_CMD_NAV_WAYPOINT,
        0, 1, 0, 0, 0, 0, 387000000, -91000000, 100.0, ML.MAV_MISSION_TYPE_MISSION,
    )
    ack = recv(m, "MISSION_ACK")
    assert ack is not None and ack.type == ML.MAV_MISSION_ACCEPTED
    # The upload that fails.
    m.mav.mission_count_send(1, 1, 2, ML.MAV_MISSION_TYPE_MISSION)
    req = recv(m, ["MISSION_REQUEST_INT", "MISSION_REQUEST"])
    assert req is not None and req.seq == 0
    m.mav.mission_item_int_send(
        1, 1, 0, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 31337,
        0, 1, 0, 0, 0, 0, 387000000, -91000000, 100.0, ML.MAV_MISSION_TYPE_MISSION,
    )
    ack = recv(m, "MISSION_ACK", timeout=1.0)
    assert ack is not None and ack.type == ML.MAV_MISSION_UNSUPPORTED
    m.mav.mission_request_list_send(1, 1, ML.MAV_MISSION_TYPE_MISSION)
    count = recv(m, "MISSION_COUNT")
    assert count is not None and count.count == 1
    m.mav.mission_request_int_send(1, 1, 0, ML.MAV_MISSION_TYPE_MISSION)
    it = recv(m, "MISSION_ITEM_INT", cond=lambda x: x.seq == 0)
    assert it is not None and it.command == ML.MAV_CMD_NAV_WAYPOINT and it.x == 387000000


def test_two_clients_get_telemetry_and_see_each_other(gateway):
    g = gateway()
    a = g.udp_client(source_system=255)
    b = g.tcp_client(source_system=254)
    assert recv(a, "ATTITUDE") is not None
    assert recv(b, "ATTITUDE") is not None
    gcs_heartbeat(a)
    gcs_heartbeat(b)
    assert recv(b, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 255) is not None
    assert recv(a, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 254) is not None
    # A message targeted at the other client's system reaches it, and only it.
    c = g.udp_client(source_system=253)
    gcs_heartbeat(c)
    time.sleep(0.2)
    a.mav.param_request_read_send(254, 190, b"SOMETHING", -1)
    got = recv(b, "PARAM_REQUEST_READ", cond=lambda p: p.get_srcSystem() == 255)
    assert got is not None and got.target_system == 254
    assert recv(c, "PARAM_REQUEST_READ", timeout=1.0) is None
    # Never echoed to its origin.
    b.mav.statustext_send(ML.MAV_SEVERITY_INFO, b"from b")
    assert recv(a, "STATUSTEXT", cond=lambda s: s.text == "from b") is not None
    assert recv(b, "STATUSTEXT", timeout=1.0, cond=lambda s: s.text == "from b") is None


def test_frames_the_dialect_cannot_decode_are_still_routed(gateway):
    """mavlink-router's semantics: a frame whose CRC checks out is routed by its header and
    its target bytes even when the gateway's dialect cannot decode it (an enum value from a
    newer MAVLink, a command number it does not know)."""
    g = gateway()
    a = g.udp_client(source_system=255)
    b = g.tcp_client(source_system=254)
    c = g.udp_client(source_system=253)
    for m in (a, b, c):
        gcs_heartbeat(m)
    time.sleep(0.2)
    # Broadcast: a HEARTBEAT of a MAV_TYPE the dialect does not have.
    a.mav.heartbeat_send(200, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    hb = recv(b, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 255 and h.type == 200)
    assert hb is not None
    assert recv(c, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 255 and h.type == 200) is not None
    # Targeted: a COMMAND_ACK for a command number the dialect does not have, for b only.
    a.mav.command_ack_send(31337, ML.MAV_RESULT_ACCEPTED, 0, 0, 254, 190)
    ack = recv(b, "COMMAND_ACK", cond=lambda k: k.command == 31337)
    assert ack is not None and ack.get_srcSystem() == 255 and ack.target_system == 254
    assert recv(c, "COMMAND_ACK", timeout=1.0, cond=lambda k: k.command == 31337) is None


def wrap_deg(a):
    return (a + 180.0) % 360.0 - 180.0


def test_attitude_agrees_with_the_simulators_truth(gateway):
    """ATTITUDE (the gateway's default filter on the head's raw samples) against SIM_STATE,
    the embedded simulator's true attitude for the same head frame (both leave in the same
    poll, ATTITUDE first). The embedded head comes with its simulated pre-flight accelerometer
    calibration; the robust filter then stays within about 0.3 deg RMS per angle here (0.07 /
    0.22 / 0.16 measured; 0.16 / 0.41 / 0.24 uncalibrated). 1 deg leaves room for a loaded host."""
    g = gateway()
    m = g.udp_client()
    m.mav.command_long_send(1, 1, ML.MAV_CMD_SET_MESSAGE_INTERVAL, 0, ML.MAVLINK_MSG_ID_SIM_STATE, 20_000, 0, 0, 0, 0, 0)
    ack = recv(m, "COMMAND_ACK", cond=lambda a: a.command == ML.MAV_CMD_SET_MESSAGE_INTERVAL)
    assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED
    time.sleep(5.0)  # let the filter converge
    while m.recv_match(blocking=False) is not None:
        pass
    errors = []
    truth = []
    last_att = None
    deadline = time.time() + 10.0
    while time.time() < deadline:
        msg = m.recv_match(type=["ATTITUDE", "SIM_STATE"], blocking=True, timeout=0.2)
        if msg is None:
            continue
        if msg.get_type() == "ATTITUDE":
            last_att = msg
        elif last_att is not None:
            truth.append((math.degrees(msg.roll), math.degrees(msg.pitch)))
            errors.append(
                [wrap_deg(math.degrees(a - b)) for a, b in
                 ((last_att.roll, msg.roll), (last_att.pitch, msg.pitch), (last_att.yaw, msg.yaw))]
            )
            last_att = None
    assert len(errors) > 300, len(errors)
    rms = [math.sqrt(sum(e[i] ** 2 for e in errors) / len(errors)) for i in range(3)]
    print(f"ATTITUDE vs SIM_STATE RMS roll/pitch/yaw {rms} deg over {len(errors)} frames")
    assert all(r < 1.0 for r in rms), f"roll/pitch/yaw RMS {rms}"
    # The truth moves (Flight 3 manoeuvres), so agreement is not two constants matching.
    spread = max(max(t[i] for t in truth) - min(t[i] for t in truth) for i in range(2))
    assert spread > 5.0, spread


def test_vibration_shows_the_engine_starting_and_the_clipping(gateway):
    """VIBRATION as QGroundControl's vibration page reads it: the simulated head's engine starts
    6 s in (5 m/s² RMS per axis, broadband at the 50 Hz sampling); before it the levels are the
    flight's own (well under 1 m/s²) and nothing clips, after it x and y read about 5 m/s² and
    the clip count rises (z, already at -1 g on a ±2 g accelerometer, clips downwards). Times
    are the gateway's own (`time_usec`, from its start, shortly before the simulated head's),
    not the test's clock."""
    g = gateway(
        head_toml="[head.sim]\n[head.sim.scenario]\n[head.sim.scenario.vibration]\n"
        "accel_rms_m_s2 = 5.0\nwindow = { start_s = 6.0, end_s = 1000.0 }\n"
    )
    m = g.udp_client()
    assert recv(m, "HEARTBEAT") is not None
    seen = []
    deadline = time.time() + 20.0
    while time.time() < deadline and (not seen or seen[-1][0] < 14.0):
        v = m.recv_match(type="VIBRATION", blocking=True, timeout=0.5)
        if v is not None:
            seen.append((v.time_usec / 1e6, v))
    quiet = [v for t, v in seen if 1.0 < t < 5.5]
    shaking = [v for t, v in seen if t > 7.0]
    assert len(quiet) >= 5 and len(shaking) >= 8, [round(t, 1) for t, _ in seen]
    assert all(max(v.vibration_x, v.vibration_y, v.vibration_z) < 1.0 for v in quiet), quiet
    assert all(v.clipping_0 == 0 for v in quiet), quiet
    for axis in ("vibration_x", "vibration_y"):
        mean = sum(getattr(v, axis) for v in shaking) / len(shaking)
        assert 4.0 < mean < 6.0, (axis, mean)
    clips = [v.clipping_0 for t, v in seen]
    assert clips == sorted(clips) and clips[-1] > 0, clips
    assert all((v.clipping_1, v.clipping_2) == (0, 0) for v in shaking)


def test_a_magnet_gets_the_compass_rejected_told_and_accepted_again(gateway):
    """A magnet beside the head from 8 s to 14 s: the attitude filter refuses the field, and the
    pilot hears of it (a WARNING, the magnetometer unhealthy in SYS_STATUS), and hears again
    once the field has been clean for 3 s. ESTIMATOR_STATUS's `mag_ratio` (QGroundControl's
    Estimator Status values) is above 1 while the field is disturbed and below it otherwise.
    Times are the gateway's own (the latest ATTITUDE's `time_boot_ms`), not the test's
    clock."""
    g = gateway(
        head_toml="[head.sim]\n[head.sim.scenario]\n[head.sim.scenario.magnet]\n"
        "hard_iron_ut = [15.0, -10.0, 5.0]\nwindow = { start_s = 8.0, end_s = 14.0 }\n"
    )
    m = g.udp_client()
    assert recv(m, "HEARTBEAT") is not None
    texts, mag_health, estimator = [], [], []
    now = 0.0
    deadline = time.time() + 30.0
    while time.time() < deadline and now < 22.0:
        x = m.recv_match(
            type=["STATUSTEXT", "SYS_STATUS", "ATTITUDE", "ESTIMATOR_STATUS"], blocking=True, timeout=0.5
        )
        if x is None:
            continue
        if x.get_type() == "ATTITUDE":
            now = x.time_boot_ms / 1000
        elif x.get_type() == "ESTIMATOR_STATUS":
            estimator.append((x.time_usec / 1e6, x))
        elif x.get_type() == "STATUSTEXT":
            texts.append((now, x.severity, x.text))
        else:
            mag_health.append((now, bool(x.onboard_control_sensors_health & ML.MAV_SYS_STATUS_SENSOR_3D_MAG)))
    compass = [(round(t, 2), sev, text) for t, sev, text in texts if "ompass" in text]
    rejected = [t for t, sev, text in compass if text == "Compass rejected by the attitude filter"]
    accepted = [t for t, sev, text in compass if text == "Compass accepted again by the attitude filter"]
    assert len(rejected) == 1 and len(accepted) == 1, compass
    # A second after the magnet comes, three after it goes.
    # (The gateway's clock starts before the simulated head is built: the head's times read
    # a little later on it, never earlier; a text leaves before the ATTITUDE of its poll.)
    assert 8.7 < rejected[0] < 10.0 and 16.7 < accepted[0] < 18.5, compass
    # Flying, the rejection does not stop an arm: no pre-arm text for it (on the ground there
    # is one: gateway/tests/vehicle_telemetry.rs).
    assert not any(text.startswith("PreArm") for _, _, text in compass), compass
    severity = {text: sev for _, sev, text in compass}
    assert severity["Compass rejected by the attitude filter"] == ML.MAV_SEVERITY_WARNING, compass
    assert severity["Compass accepted again by the attitude filter"] == ML.MAV_SEVERITY_INFO, compass
    # SYS_STATUS (1 Hz): healthy before, unhealthy while rejected, healthy after.
    assert all(ok for t, ok in mag_health if t < rejected[0] - 0.1), mag_health
    assert not any(ok for t, ok in mag_health if rejected[0] + 1.1 < t < accepted[0] - 0.1), mag_health
    assert all(ok for t, ok in mag_health if t > accepted[0] + 1.1), mag_health
    # ESTIMATOR_STATUS (1 Hz): a good attitude and the GPS's velocity and position all along;
    # the magnetometer's test ratio (the largest of the last 0.5-1 s) above 1 only while the
    # magnet is there. The GPS velocity agrees with the filter throughout.
    good = ML.ESTIMATOR_ATTITUDE | ML.ESTIMATOR_VELOCITY_HORIZ | ML.ESTIMATOR_POS_HORIZ_ABS
    ratios = [(round(t, 1), round(e.mag_ratio, 2)) for t, e in estimator]
    assert len(estimator) >= 18, ratios
    assert all(e.flags & good == good for t, e in estimator if t > 3.0), ratios
    assert all(0.0 < e.vel_ratio < 1.0 for t, e in estimator if t > 3.0), [e.vel_ratio for _, e in estimator]
    before = [r for t, r in ratios if 3.0 < t < 7.8]
    during = [r for t, r in ratios if 9.0 < t < 13.8]
    after = [r for t, r in ratios if t > 16.0]
    assert before and during and after, ratios
    assert all(0.0 < r < 1.0 for r in before + after), ratios
    assert all(r > 1.0 for r in during), ratios


def test_bad_input_on_every_endpoint_is_counted_and_survived(gateway):
    g = gateway()
    a = g.udp_client()
    b = g.tcp_client()
    good = a.mav.heartbeat_encode(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(a.mav)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    for m in (a, b):
        m.write(b"\x00garbage\xfe\xfd" * 20)
        m.write(bytes(bad_crc))
        m.write(good[: len(good) // 2])  # truncated
    # Raw socket on the UDP server too: a datagram of noise.
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.sendto(bytes(range(256)), ("127.0.0.1", g.udp_port))
    time.sleep(0.5)
    # Both clients still served.
    for m in (a, b):
        m.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        assert recv(m, "COMMAND_ACK", cond=lambda x: x.command == ML.MAV_CMD_REQUEST_MESSAGE) is not None
    log = g.stop()
    assert "bad MAVLink input" in log
    # Per-client counters in the shutdown summary.
    lines = [l for l in log.splitlines() if "bad CRC" in l and "garbage bytes" in l]
    assert any("tcp-server" in l and " 0 bad CRC" not in l for l in lines), "\n".join(lines)
    assert any("udp-server" in l and " 0 bad CRC" not in l for l in lines), "\n".join(lines)


def test_a_routing_loop_sending_our_frames_back_is_cut_and_reported_once(gateway):
    """A UDP peer that sends everything it gets straight back (two routers pointed at each
    other): the vehicle's frames that come back are dropped and counted, so a ground station
    sees each of them once, not twice; the log says so once."""
    import threading

    g = gateway()
    gcs = g.udp_client(source_system=255)
    assert recv(gcs, "ATTITUDE") is not None
    loop = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    loop.settimeout(0.2)
    hello = gcs.mav.heartbeat_encode(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    hello.pack(gcs.mav)
    loop.sendto(hello.get_msgbuf(), ("127.0.0.1", g.udp_port))
    echoed = [0]
    stop = threading.Event()

    def echo():
        while not stop.is_set():
            try:
                data, peer = loop.recvfrom(65536)
            except socket.timeout:
                continue
            loop.sendto(data, peer)
            echoed[0] += 1

    t = threading.Thread(target=echo, daemon=True)
    t.start()
    try:
        time.sleep(1.0)
        # Every ATTITUDE of the vehicle once: a loop would bring each back a second time.
        stamps = []
        start = time.time()
        while time.time() - start < 3.0:
            m = gcs.recv_match(type="ATTITUDE", blocking=True, timeout=0.2)
            if m is not None and (m.get_srcSystem(), m.get_srcComponent()) == (1, 1):
                stamps.append(m.time_boot_ms)
    finally:
        stop.set()
        t.join()
    assert echoed[0] > 100, echoed
    assert len(stamps) > 100, len(stamps)
    repeated = len(stamps) - len(set(stamps))
    assert repeated == 0, f"{repeated} of {len(stamps)} ATTITUDE arrived twice"
    log = g.stop()
    assert log.count("frames with the vehicle's own system and component ids") == 1, log
    own = [l for l in log.splitlines() if "with the vehicle's own ids" in l]
    assert any(" 0 with the vehicle's own ids" not in l for l in own), "\n".join(own)


def test_two_routers_pointed_at_each_other_do_not_loop(gateway):
    """A second router (here a Python relay) that the gateway reaches through its udp-client
    and that also talks to the gateway's udp-server, relaying each side to the other: every
    ground station frame would go round for ever (mavlink-router issue #249). Frames the loop
    brings back are dropped as repeats: a ground station's STATUSTEXT reaches the other
    station once, and the relay's traffic stays that of the telemetry."""
    import threading

    from conftest import free_port

    relay_port, udp_port, tcp_port = free_port(), free_port(), free_port(socket.SOCK_STREAM)
    relay_a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the gateway's udp-client peer
    relay_a.bind(("127.0.0.1", relay_port))
    relay_a.settimeout(0.1)
    g = gateway(
        endpoints=(
            f'[[mavlink.endpoints]]\nkind = "udp-server"\nbind = "127.0.0.1:{udp_port}"\n\n'
            f'[[mavlink.endpoints]]\nkind = "tcp-server"\nbind = "127.0.0.1:{tcp_port}"\n\n'
            f'[[mavlink.endpoints]]\nkind = "udp-client"\naddress = "127.0.0.1:{relay_port}"\n'
        )
    )
    g.udp_port, g.tcp_port = udp_port, tcp_port
    relay_b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a client of the udp-server
    relay_b.settimeout(0.1)
    stop = threading.Event()
    relayed = [0]
    peer_a = [None]

    def pump(src, dst, to):
        while not stop.is_set():
            try:
                data, peer = src.recvfrom(65536)
            except socket.timeout:
                continue
            if src is relay_a:
                peer_a[0] = peer
            target = to() if callable(to) else to
            if target is not None:
                dst.sendto(data, target)
                relayed[0] += 1

    threads = [
        threading.Thread(target=pump, args=(relay_a, relay_b, ("127.0.0.1", g.udp_port)), daemon=True),
        threading.Thread(target=pump, args=(relay_b, relay_a, lambda: peer_a[0]), daemon=True),
    ]
    for t in threads:
        t.start()
    try:
        a = g.udp_client(source_system=255)
        b = g.tcp_client(source_system=254)
        # Both are clients of the gateway before anything is sent.
        assert recv(a, "ATTITUDE") is not None
        assert recv(b, "ATTITUDE") is not None
        time.sleep(1.0)
        before = relayed[0]
        a.mav.statustext_send(ML.MAV_SEVERITY_INFO, b"loop probe")
        got = 0
        start = time.time()
        while time.time() - start < 2.0:
            m = b.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
            if m is not None and m.text == "loop probe":
                got += 1
        rate = (relayed[0] - before) / 2.0
    finally:
        stop.set()
        for t in threads:
            t.join()
    assert got == 1, f"the other station saw the probe {got} times"
    # The vehicle's telemetry to the udp-client, relayed once to the udp-server (a few hundred
    # frames/s in a few datagrams); a loop runs as fast as the relay can go.
    assert rate < 400, f"{rate:.0f} datagrams/s relayed"
    log = g.stop()
    # Reported once by each side of the relay.
    warned = [l for l in log.splitlines() if "a frame arrives here that had arrived already" in l]
    assert len(warned) == 2, "\n".join(warned)
    assert any("client=udp-client" in l for l in warned) and any("client=udp-server" in l for l in warned)
