"""Pre-flight calibration (MAV_CMD_PREFLIGHT_CALIBRATION) from real clients, with the
simulated head parked on the ground (`flight = "parked"`) and its airspeed sensor 25 Pa off
(6.4 m/s standing still), 2° nose up on its wheels: pymavlink's command and MAVProxy's
`calpress`, `gyrocal` and `ahrstrim`. The thesis's gyro is off by −2.835, 4.345 and −0.728 °/s
(its sensor model); the calibration must find that, store it, take it off the filter's input
and keep it across a restart; the level calibration makes the parked attitude read level.

MAVSDK's calibration plugin is not tested: MAVSDK 4 answers Unsupported for any autopilot
but PX4 without sending the command (checked with MAVSDK_COMMAND_DEBUGGING), and this vehicle
says MAV_AUTOPILOT_GENERIC."""

import math
import time

from conftest import Gateway, free_port, recv
from test_mavproxy import MavProxy

OFFSET_PA = 25.0
PARKED = (
    '[head.sim]\n[head.sim.scenario]\nflight = "parked"\nthen = "parked"\n'
    f"[head.sim.scenario.sensors]\ndiff_pressure_offset_pa = {OFFSET_PA}\n"
)
GYRO_BIAS_DEG_S = (-2.835, 4.345, -0.728)
GYRO_AXES = ("INS_GYROFFS_X", "INS_GYROFFS_Y", "INS_GYROFFS_Z")
CMD = 241  # MAV_CMD_PREFLIGHT_CALIBRATION


def calibrate(m, *params):
    m.mav.command_long_send(1, 1, CMD, 0, *params)


def ack(m):
    return recv(m, "COMMAND_ACK", cond=lambda a: a.command == CMD)


def await_texts(m, want, timeout=8.0):
    """Every STATUSTEXT until one starts with `want`, and every PARAM_VALUE meanwhile."""
    texts, values = [], {}
    deadline = time.time() + timeout
    while time.time() < deadline:
        x = m.recv_match(type=["STATUSTEXT", "PARAM_VALUE"], blocking=True, timeout=0.5)
        if x is None:
            continue
        if x.get_type() == "PARAM_VALUE":
            values[x.param_id] = x.param_value
            continue
        texts.append(x.text)
        if x.text.startswith(want):
            # The parameters go out on the same poll as the texts (just before them); read
            # what else is under way.
            end = time.time() + 0.5
            while time.time() < end:
                p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
                if p is not None:
                    values[p.param_id] = p.param_value
            return texts, values
    raise AssertionError(f"no {want!r} within {timeout} s: {texts}")


def airspeeds(m, seconds):
    out = []
    end = time.time() + seconds
    while time.time() < end:
        h = m.recv_match(type="VFR_HUD", blocking=True, timeout=0.5)
        if h is not None:
            out.append(h.airspeed)
    assert out, "no VFR_HUD"
    return out


def read_param(m, name):
    m.mav.param_request_read_send(1, 1, name.encode(), -1)
    return recv(m, "PARAM_VALUE", cond=lambda p: p.param_id == name).param_value


def test_pymavlink_calibrates_the_airspeed_and_the_gyro_at_rest_and_it_is_kept(binaries, tmp_path):
    params = tmp_path / "params.txt"
    extra = f'[vehicle]\nparams_path = "{params}"\n'
    g = Gateway(binaries["gateway"], tmp_path, head_toml=PARKED, extra_toml=extra).start()
    try:
        m = g.udp_client()
        # Parked: still over the ground, and the uncalibrated pitot reading 6.4 m/s.
        before = airspeeds(m, 1.5)
        still = math.sqrt(2 * OFFSET_PA / 1.225)
        assert abs(sum(before) / len(before) - still) < 0.6, before
        assert recv(m, "VFR_HUD").groundspeed < 1.0
        # The gyro as measured, in SCALED_IMU (mrad/s) and RAW_IMU (counts, 14.375 per °/s).
        raw_before = recv(m, "RAW_IMU")
        scaled = recv(m, "SCALED_IMU")
        assert abs(math.degrees(scaled.ygyro / 1000) - GYRO_BIAS_DEG_S[1]) < 0.2, scaled

        # Armed: refused, nothing starts (forced arming: the pre-arm checks do not matter here).
        m.mav.command_long_send(1, 1, 400, 0, 1, 2989, 0, 0, 0, 0, 0)
        assert recv(m, "COMMAND_ACK", cond=lambda a: a.command == 400).result == 0
        calibrate(m, 0, 0, 0, 0, 0, 2, 0)
        assert ack(m).result == 1  # TEMPORARILY_REJECTED
        assert recv(m, "STATUSTEXT").text == "Calibration refused: armed"
        m.mav.command_long_send(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)
        assert recv(m, "COMMAND_ACK", cond=lambda a: a.command == 400).result == 0

        # The airspeed sensor (param6 = 2).
        calibrate(m, 0, 0, 0, 0, 0, 2, 0)
        assert ack(m).result == 0
        texts, values = await_texts(m, "[cal] calibration done: airspeed")
        assert texts[0] == "[cal] calibration started: 2 airspeed", texts
        assert "[cal] progress <50>" in texts, texts
        assert abs(values["ARSPD_OFFSET"] - OFFSET_PA) < 1.0, values
        after = airspeeds(m, 2.0)[5:]
        # What is left is the sensor's 1 Pa of noise (a positive 1 Pa reads 1.3 m/s).
        assert sum(after) / len(after) < 1.5 and max(after) < 3.0, after

        # The gyro (param1 = 1): the thesis's offsets, within a tenth of a degree per second.
        calibrate(m, 1, 0, 0, 0, 0, 0, 0)
        assert ack(m).result == 0
        texts, values = await_texts(m, "[cal] calibration done: gyro")
        assert any(t.startswith("Gyro offsets ") and t.endswith(" deg/s") for t in texts), texts
        for name, bias in zip(GYRO_AXES, GYRO_BIAS_DEG_S):
            assert abs(math.degrees(values[name]) - bias) < 0.1, (name, values)
        # SCALED_IMU and HIGHRES_IMU now read the still aircraft's rate (zero, within the
        # 0.07 °/s of a count); RAW_IMU's counts are the sensor's, as before.
        time.sleep(0.3)
        scaled = recv(m, "SCALED_IMU")
        highres = recv(m, "HIGHRES_IMU")
        raw = recv(m, "RAW_IMU")
        for w in (scaled.xgyro / 1000, scaled.ygyro / 1000, scaled.zgyro / 1000,
                  highres.xgyro, highres.ygyro, highres.zgyro):
            assert abs(math.degrees(w)) < 0.15, (scaled, highres)
        assert abs(raw.ygyro - raw_before.ygyro) <= 2, (raw, raw_before)
        assert abs(raw.ygyro / 14.375 - GYRO_BIAS_DEG_S[1]) < 0.2, raw
        # The filter restarted (see the log below): the body rates, the gyro less the offsets
        # and the filter's bias, read zero, the attitude is the parked one (2° nose up, wings
        # level). That the filter integrates the calibrated rate is adapter.rs's test.
        deadline = time.time() + 10
        while True:
            a = recv(m, "ATTITUDE")
            settled = abs(math.degrees(a.pitch) - 2.0) < 0.5 and abs(math.degrees(a.roll)) < 0.5
            if settled or time.time() > deadline:
                break
        assert settled, a
        for rate in (a.rollspeed, a.pitchspeed, a.yawspeed):
            assert abs(math.degrees(rate)) < 0.2, a

        # The level (param5 = 2): the aircraft as it stands is level from now on.
        calibrate(m, 0, 0, 0, 0, 2, 0, 0)
        assert ack(m).result == 0
        texts, values = await_texts(m, "[cal] calibration done: level")
        assert abs(math.degrees(values["AHRS_TRIM_Y"]) - 2.0) < 0.5, values
        assert abs(math.degrees(values["AHRS_TRIM_X"])) < 0.5, values
        a = recv(m, "ATTITUDE")
        assert abs(math.degrees(a.pitch)) < 0.3 and abs(math.degrees(a.roll)) < 0.3, a
        log = g.stop()
        assert "gyro calibrated" in log and "attitude filter restarted" in log, log
    finally:
        g.stop()

    # A restart reads them back and applies them from the first frame.
    g = Gateway(binaries["gateway"], tmp_path, head_toml=PARKED, extra_toml=extra).start()
    try:
        m = g.udp_client()
        assert abs(read_param(m, "ARSPD_OFFSET") - OFFSET_PA) < 1.0
        assert abs(math.degrees(read_param(m, "INS_GYROFFS_Y")) - 4.345) < 0.1
        after = airspeeds(m, 1.5)
        assert sum(after) / len(after) < 1.5, after
        a = recv(m, "ATTITUDE", cond=lambda a: a.time_boot_ms > 3000, timeout=6)
        assert abs(math.degrees(a.pitch)) < 0.5, a
    finally:
        g.stop()


def test_a_calibration_fails_when_the_aircraft_moves_and_changes_nothing(binaries, tmp_path):
    """Launched into the circuit 6 s in, during a gyro calibration started 5–5.5 s in: it
    sees the motion and fails; the offsets stay 0. In flight a new one is refused."""
    from test_selector import ScenarioGateway

    g = ScenarioGateway(
        binaries["gateway"], tmp_path,
        'flight = "parked"\nthen = "parked"\n[[event]]\nat_s = 6.0\nflight = "circuit"\n',
    ).start()
    try:
        m = g.udp_client()
        a = recv(m, "ATTITUDE", cond=lambda a: a.time_boot_ms >= 5000, timeout=10)
        assert a.time_boot_ms < 5500, a
        calibrate(m, 1, 0, 0, 0, 0, 0, 0)
        assert ack(m).result == 0
        texts, values = await_texts(m, "[cal] calibration failed: ", timeout=10)
        assert texts[-1] == "[cal] calibration failed: moving, keep it still", texts
        assert not values, values
        for name in GYRO_AXES:
            assert read_param(m, name) == 0.0
        recv(m, "VFR_HUD", cond=lambda h: h.groundspeed > 10, timeout=5)
        calibrate(m, 1, 0, 0, 0, 0, 0, 0)
        assert ack(m).result == 1
        assert recv(m, "STATUSTEXT").text == "Calibration refused: moving"
    finally:
        g.stop()


def test_mavproxy_calpress_gyrocal_and_ahrstrim(binaries, tmp_path):
    """MAVProxy's own commands: `calpress` (ArduPilot's ground-pressure calibration, which
    zeroes the airspeed sensor too), `gyrocal` and `ahrstrim` (the level)."""
    port = free_port()
    g = Gateway(
        binaries["gateway"], tmp_path, head_toml=PARKED,
        endpoints=f'[[mavlink.endpoints]]\nkind = "udp-client"\naddress = "127.0.0.1:{port}"\n',
    ).start()
    mp = MavProxy(f"udpin:127.0.0.1:{port}", tmp_path / "mavproxy-cal")
    try:
        mp.wait_for("Detected vehicle 1:1", timeout=60)
        mp.wait_for("Received", timeout=30)  # the parameters
        mp.command("calpress")
        mp.wait_for_all(["PREFLIGHT_CALIBRATION: ACCEPTED", "[cal] calibration done: airspeed"], timeout=15)
        mp.command("gyrocal")
        mp.wait_for_all(["PREFLIGHT_CALIBRATION: ACCEPTED", "[cal] calibration done: gyro"], timeout=15)
        mp.command("ahrstrim")
        mp.wait_for_all(["PREFLIGHT_CALIBRATION: ACCEPTED", "[cal] calibration done: level"], timeout=15)
        # MAVProxy's copy of the parameters follows the vehicle's PARAM_VALUEs.
        deadline = time.time() + 10
        while True:
            seen = len(mp.all)
            mp.command("param show ARSPD_OFFSET")
            mp.command("param show INS_GYROFFS_Z")
            mp.command("param show AHRS_TRIM_Y")
            time.sleep(0.5)
            names = ("ARSPD_OFFSET", "INS_GYROFFS_Z", "AHRS_TRIM_Y")
            shown = {l.split()[-2]: float(l.split()[-1]) for _, l in mp.all[seen:]
                     if len(l.split()) >= 2 and l.split()[-2] in names}
            if len(shown) == 3 and all(shown.values()):
                break
            assert time.time() < deadline, mp.output()
        assert abs(shown["ARSPD_OFFSET"] - OFFSET_PA) < 1.0, shown
        assert abs(math.degrees(shown["INS_GYROFFS_Z"]) - GYRO_BIAS_DEG_S[2]) < 0.1, shown
        assert abs(math.degrees(shown["AHRS_TRIM_Y"]) - 2.0) < 0.5, shown
    finally:
        mp.stop()
        g.stop()
