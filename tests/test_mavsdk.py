"""MAVSDK's real server (`mavsdk_server` from the PyPI package `mavsdk-grpc`) through the
gateway (issue 6 §2): discovery, telemetry (attitude_euler, position, gps_info, rc_status,
health, flight_mode, actuator_output_status), param get and set, arm, and the Mission plugin's
upload, download and clear.

mavsdk_server listens for the vehicle on `udpin://127.0.0.1:PORT` (the gateway's udp-client
endpoint sends there, as a vehicle sends to a ground station) and serves gRPC on a free port;
the Python wrapper connects to that port (it does not start a server of its own)."""

import asyncio
import math
import socket
import subprocess
import time
from pathlib import Path

import mavsdk_grpc as mavsdk
import pytest
from pymavlink import mavutil
from mavsdk_grpc import System
from mavsdk_grpc.telemetry import FlightMode

from conftest import Gateway, free_port, recv

SERVER = Path(mavsdk.__file__).parent / "bin" / "mavsdk_server"


def free_tcp_port():
    return free_port(socket.SOCK_STREAM)


class MavsdkServer:
    def __init__(self, workdir, mavlink_port):
        self.grpc_port = free_tcp_port()
        self.log_path = Path(workdir) / f"mavsdk_server-{self.grpc_port}.log"
        self.log = open(self.log_path, "w")
        self.proc = subprocess.Popen(
            [str(SERVER), "-p", str(self.grpc_port), f"udpin://127.0.0.1:{mavlink_port}"],
            stdout=self.log, stderr=subprocess.STDOUT,
        )

    def read_log(self):
        return self.log_path.read_text()

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()
        return self.read_log()


async def first(stream, timeout=10.0, cond=None):
    """The first item of an async generator (satisfying `cond`), or a timeout error."""
    async def take():
        async for item in stream:
            if cond is None or cond(item):
                return item
    return await asyncio.wait_for(take(), timeout)


@pytest.fixture
def make_stack(binaries, tmp_path):
    """Starts a gateway with a udp-client endpoint to a running mavsdk_server (and a
    udp-server for a pymavlink client that checks what MAVSDK reports)."""
    started = []

    def make(**gateway_kw):
        port = free_port()
        g = Gateway(binaries["gateway"], tmp_path, **gateway_kw)
        g.config.write_text(
            g.config.read_text()
            + f'\n[[mavlink.endpoints]]\nkind = "udp-client"\naddress = "127.0.0.1:{port}"\n'
        )
        server = MavsdkServer(tmp_path, port)
        started.append((g, server))
        g.start()
        return g, server

    yield make
    for g, server in started:
        print(server.stop())
        g.stop()


@pytest.fixture
def stack(make_stack):
    return make_stack()


async def connect(server, timeout=20.0):
    drone = System(mavsdk_server_address="127.0.0.1", port=server.grpc_port)
    # The gRPC port opens once mavsdk_server has discovered the vehicle.
    deadline = time.time() + timeout
    while True:
        try:
            with socket.create_connection(("127.0.0.1", server.grpc_port), timeout=0.5):
                break
        except OSError:
            assert server.proc.poll() is None, server.read_log()
            assert time.time() < deadline, "mavsdk_server never opened its gRPC port:\n" + server.read_log()
            await asyncio.sleep(0.2)
    await drone.connect()
    state = await first(drone.core.connection_state(), cond=lambda s: s.is_connected)
    assert state.is_connected
    return drone


def run(coro):
    return asyncio.run(coro)


def test_discovery_and_telemetry(stack):
    g, server = stack

    async def body():
        drone = await connect(server)
        m = g.udp_client()
        info = await drone.info.get_identification()
        assert info.hardware_uid  # from AUTOPILOT_VERSION.uid
        euler = await first(drone.telemetry.attitude_euler())
        for v in (euler.roll_deg, euler.pitch_deg, euler.yaw_deg):
            assert math.isfinite(v)
        assert abs(euler.roll_deg) < 90 and abs(euler.pitch_deg) < 90
        pos = await first(drone.telemetry.position(), cond=lambda p: p.latitude_deg != 0)
        # What the gateway sends, straight from the wire, at nearly the same time (the
        # aircraft flies at ~20 m/s: 0.001 deg is ~100 m).
        gpi = recv(m, "GLOBAL_POSITION_INT", cond=lambda x: x.lat != 0)
        assert abs(pos.latitude_deg - gpi.lat * 1e-7) < 1e-3, (pos.latitude_deg, gpi)
        assert abs(pos.longitude_deg - gpi.lon * 1e-7) < 1e-3, (pos.longitude_deg, gpi)
        assert abs(pos.absolute_altitude_m - gpi.alt * 1e-3) < 10, (pos.absolute_altitude_m, gpi)
        assert abs(pos.relative_altitude_m - gpi.relative_alt * 1e-3) < 10
        gps = await first(drone.telemetry.gps_info())
        assert gps.num_satellites > 4, gps
        assert gps.fix_type.name in ("FIX_3D", "FIX_DGPS", "RTK_FLOAT", "RTK_FIXED"), gps
        rc = await first(drone.telemetry.rc_status(), cond=lambda r: r.is_available)
        assert rc.was_available_once
        # Every RC input has pulses: 100 % (not 255, "unknown", which MAVSDK skips).
        assert rc.signal_strength_percent == 100, rc
        # BATTERY_STATUS: the processing battery (id 0) with its charge, and the actuation
        # battery (id 1), as QGroundControl shows them.
        bats = {}

        def both(b):
            bats[b.id] = b
            return len(bats) == 2

        await first(drone.telemetry.battery(), cond=both)
        sys_status = recv(m, "SYS_STATUS")
        assert abs(bats[0].voltage_v - sys_status.voltage_battery / 1000) < 0.2, (bats, sys_status)
        assert 0 <= bats[0].remaining_percent <= 100, bats
        assert 5.0 < bats[1].voltage_v < 30.0, bats
        # HIGHRES_IMU: the sensors in SI units, as the head read them.
        imu = await first(drone.telemetry.imu())
        a, w, f = imu.acceleration_frd, imu.angular_velocity_frd, imu.magnetic_field_frd
        accel = math.sqrt(a.forward_m_s2**2 + a.right_m_s2**2 + a.down_m_s2**2)
        assert 5.0 < accel < 15.0, a  # a flying aircraft: about g
        assert all(abs(x) < 5.0 for x in (w.forward_rad_s, w.right_rad_s, w.down_rad_s)), w
        field = math.sqrt(f.forward_gauss**2 + f.right_gauss**2 + f.down_gauss**2)
        assert 0.1 < field < 1.0, f  # the earth's field, 0.25-0.65 G
        assert -40.0 < imu.temperature_degc < 60.0, imu.temperature_degc
        hr = recv(m, "HIGHRES_IMU")
        assert hr is not None and abs(hr.temperature - imu.temperature_degc) < 1.0, hr
        health = await first(drone.telemetry.health(), cond=lambda h: h.is_home_position_ok)
        assert health.is_gyrometer_calibration_ok, health
        assert health.is_accelerometer_calibration_ok, health
        assert health.is_magnetometer_calibration_ok, health
        assert health.is_global_position_ok and health.is_local_position_ok, health
        assert health.is_armable, health
        assert await first(drone.telemetry.health_all_ok())
        home = await first(drone.telemetry.home())
        hp = recv(m, "HOME_POSITION", timeout=5)
        assert abs(home.latitude_deg - hp.latitude * 1e-7) < 1e-6, (home.latitude_deg, hp)
        mode = await first(drone.telemetry.flight_mode())
        return mode

    mode = run(body())
    # ArduPlane numbering (MANUAL = custom_mode 0) decoded PX4-style: main mode 0 is no PX4
    # mode, so MAVSDK reports UNKNOWN (see test_flight_mode_px4_numbering for the option).
    assert mode == FlightMode.UNKNOWN, mode


def test_param_get_and_set(stack):
    g, server = stack

    async def body():
        drone = await connect(server)
        before = await drone.param.get_param_float("ACT1_MIN")
        await drone.param.set_param_float("ACT1_MIN", before - 7.5)
        after = await drone.param.get_param_float("ACT1_MIN")
        everything = await drone.param.get_all_params()
        return before, after, everything

    before, after, everything = run(body())
    assert after == pytest.approx(before - 7.5)
    names = {p.name for p in everything.float_params}
    assert "ACT1_MIN" in names and len(names) > 10
    # Parameters are REAL32 only: nothing shows up as an integer.
    assert not everything.int_params


def test_arm_and_disarm_in_flight(stack):
    """The simulated aircraft flies: MAVSDK's `disarm` (param2 0) is refused, as ArduPlane and
    PX4 refuse it, and `kill` (param2 21196, the force code) disarms."""
    g, server = stack

    async def body():
        drone = await connect(server)
        await drone.action.arm()
        armed = await first(drone.telemetry.armed(), cond=lambda a: a)
        refused = None
        try:
            await drone.action.disarm()
        except mavsdk.action.ActionError as e:
            refused = e._result.result
        await asyncio.sleep(0.5)
        still_armed = await first(drone.telemetry.armed())
        await drone.action.kill()
        disarmed = await first(drone.telemetry.armed(), cond=lambda a: not a)
        return armed, refused, still_armed, disarmed

    armed, refused, still_armed, disarmed = run(body())
    assert armed is True
    assert refused is not None, "disarm in flight was accepted"
    assert still_armed is True
    assert disarmed is False


def test_is_armable_follows_the_pre_arm_checks(make_stack):
    """MAVSDK's `health.is_armable` reads SYS_STATUS's pre-arm bit: false while the safety
    pilot's receiver has no signal (and `arm` is refused), true again once it is back."""
    g, server = make_stack(
        head_toml='[head.sim]\n[head.sim.scenario]\n[[head.sim.scenario.event]]\nat_s = 0.0\nrc_signal = "lost"\n'
        '[[head.sim.scenario.event]]\nat_s = 12.0\nrc_signal = "ok"\n',
    )

    def ask_why():
        # MAV_CMD_RUN_PREARM_CHECKS from a pymavlink client: the failing check, to it.
        m = g.udp_client()
        m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_RUN_PREARM_CHECKS, 0, 0, 0, 0, 0, 0, 0, 0)
        return recv(m, "STATUSTEXT", timeout=3.0, cond=lambda t: "re-arm" in t.text or "reArm" in t.text)

    async def body():
        drone = await connect(server)
        # (A SYS_STATUS has arrived: the sensors read healthy, only the pre-arm bit is clear.)
        lost = await first(
            drone.telemetry.health(), cond=lambda h: h.is_gyrometer_calibration_ok and not h.is_armable
        )
        why = await asyncio.to_thread(ask_why)
        refused = None
        try:
            await drone.action.arm()
        except mavsdk.action.ActionError as e:
            refused = e._result.result
        back = await first(drone.telemetry.health(), timeout=20.0, cond=lambda h: h.is_armable)
        await drone.action.arm()
        armed = await first(drone.telemetry.armed(), cond=lambda a: a)
        return lost, why, refused, back, armed

    lost, why, refused, back, armed = run(body())
    assert not lost.is_armable and lost.is_accelerometer_calibration_ok, lost
    # What clears the bit then: the receiver.
    assert why is not None and why.text == "PreArm: no RC receiver signal", why
    assert refused is not None, "arm without an RC signal was accepted"
    assert back.is_armable and armed


def test_flight_mode_px4_numbering(make_stack):
    """With `[vehicle] mode_numbering = "px4"` MAVSDK decodes the modes: MANUAL, and MISSION
    once MAVSDK asks for it (start_mission: DO_SET_MODE main 4 sub 4) while the selector's
    gates are open (the pilot's switch on Auto in the scenario, MAVSDK's own heartbeat as the
    controlling client's)."""
    g, server = make_stack(
        head_toml='[head.sim]\n[head.sim.scenario]\nrc_switch = "auto"\n',
        extra_toml='[vehicle]\nmode_numbering = "px4"\n',
    )

    async def body():
        drone = await connect(server)
        manual = await first(drone.telemetry.flight_mode())
        # MAVSDK heartbeats at 1 Hz from discovery on: until the gateway has seen its first
        # one, the controller gate is closed and the request DENIED; ask again, as a ground
        # station does.
        deadline = time.time() + 5.0
        while True:
            try:
                await drone.mission.start_mission()
                break
            except mavsdk.mission.MissionError:
                assert time.time() < deadline, "start_mission denied for 5 s"
                await asyncio.sleep(0.5)
        auto = await first(drone.telemetry.flight_mode(), cond=lambda m: m != FlightMode.MANUAL)
        return manual, auto

    manual, auto = run(body())
    assert manual == FlightMode.MANUAL
    assert auto == FlightMode.MISSION


def test_actuator_output_status_shows_what_the_head_drives(stack):
    """MAVSDK's actuator_output_status (ACTUATOR_OUTPUT_STATUS) carries the head's eight servo
    outputs: output 6, open to every client in Manual, commanded to 1800 us over pymavlink,
    reads 1800 in MAVSDK, and outputs 1-4 agree with SERVO_OUTPUT_RAW's pilot values."""
    g, server = stack

    async def body():
        drone = await connect(server)
        m = g.udp_client()
        m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_SERVO, 0, 6, 1800, 0, 0, 0, 0, 0)
        ack = recv(m, "COMMAND_ACK", cond=lambda a: a.command == mavutil.mavlink.MAV_CMD_DO_SET_SERVO)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        status = await first(
            drone.telemetry.actuator_output_status(), cond=lambda s: len(s.actuator) > 5 and s.actuator[5] == 1800
        )
        raw = recv(m, "SERVO_OUTPUT_RAW")
        return status, raw

    status, raw = run(body())
    assert status.active == 8, status
    assert all(800 <= a <= 2200 for a in status.actuator[:8]), status.actuator
    assert raw.servo6_raw == 1800, raw
    # The pilot's sticks move slowly: the two messages, a few tens of ms apart, agree.
    for i in range(4):
        assert abs(status.actuator[i] - getattr(raw, f"servo{i + 1}_raw")) <= 50, (status.actuator, raw)


def test_mission_upload_download_and_clear(stack):
    """MAVSDK's Mission plugin: a three-waypoint plan uploads (MISSION_ITEM_INT, the
    MISSION_INT capability), downloads unchanged, is what a pymavlink client downloads too,
    and clears."""
    from mavsdk_grpc.mission import MissionItem, MissionPlan

    g, server = stack
    points = [(-22.9001, -43.2001, 50.0), (-22.9011, -43.2023, 60.0), (-22.8995, -43.2042, 70.0)]

    def item(lat, lon, alt):
        return MissionItem(
            lat, lon, alt, 20.0, True, float("nan"), float("nan"), MissionItem.CameraAction.NONE,
            float("nan"), float("nan"), 5.0, float("nan"), float("nan"), MissionItem.VehicleAction.NONE,
        )

    async def body():
        drone = await connect(server)
        await drone.mission.upload_mission(MissionPlan([item(*p) for p in points]))
        down = await drone.mission.download_mission()
        m = g.udp_client()
        m.mav.mission_request_list_send(1, 1, 0)
        count = recv(m, "MISSION_COUNT", timeout=3)
        items = []
        for seq in range(count.count if count else 0):
            m.mav.mission_request_int_send(1, 1, seq, 0)
            items.append(recv(m, "MISSION_ITEM_INT", timeout=3, cond=lambda i, seq=seq: i.seq == seq))
        m.mav.mission_ack_send(1, 1, 0, 0)
        await drone.mission.clear_mission()
        m.mav.mission_request_list_send(1, 1, 0)
        after = recv(m, "MISSION_COUNT", timeout=3)
        return down, items, after

    down, items, after = run(body())
    # MAVSDK sends each waypoint as NAV_WAYPOINT, with DO_CHANGE_SPEED items for the speed.
    waypoints = [i for i in items if i.command == mavutil.mavlink.MAV_CMD_NAV_WAYPOINT]
    assert [(i.x, i.y) for i in waypoints] == [(round(lat * 1e7), round(lon * 1e7)) for lat, lon, _ in points], items
    assert [i.z for i in waypoints] == [alt for _, _, alt in points]
    speeds = [i for i in items if i.command == mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED]
    assert speeds and all(i.param2 == 20.0 for i in speeds), items
    got = [(i.latitude_deg, i.longitude_deg, i.relative_altitude_m) for i in down.mission_items]
    assert len(got) == 3, got
    for (lat, lon, alt), (glat, glon, galt) in zip(points, got):
        assert abs(lat - glat) < 1e-6 and abs(lon - glon) < 1e-6 and abs(alt - galt) < 0.01, got
    assert after is not None and after.count == 0, after
