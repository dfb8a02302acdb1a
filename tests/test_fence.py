"""The geofence from real clients, on the simulated head flying its circuit (25 m/s round a
750 m rectangle): pymavlink uploads a fence over the mission protocol and the aircraft, in
Auto, flies out of it; MAVProxy's `fence load`, `fence disable` / `fence enable` and its fence
module's reading of SYS_STATUS; MAVSDK's Geofence plugin uploads, downloads and clears one.

A breach (or a fence with no position to check it) closes the selector's gate (f): Auto
falls back to Manual and stays refused until the aircraft has been back inside for 2 s."""

import asyncio
import math
import time

from pymavlink import mavutil

from conftest import Gateway, free_port, recv
from test_mavproxy import MavProxy
import test_mavsdk
import test_selector
from test_mavsdk import connect, run
from test_selector import AUTO, MANUAL, client, engage_auto

# Their fixtures, for the tests here.
make_stack = test_mavsdk.make_stack
scenario_gateway = test_selector.scenario_gateway

ML = mavutil.mavlink
EARTH_RADIUS_M = 6_371_000.0
GEOFENCE = ML.MAV_SYS_STATUS_GEOFENCE


def offset(lat, lon, east_m, north_m):
    """The point `east_m` east and `north_m` north of (lat, lon), degrees."""
    return (
        lat + math.degrees(north_m / EARTH_RADIUS_M),
        lon + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat)))),
    )


def distance_m(lat1, lon1, lat2, lon2):
    p1, p2 = math.radians(lat1), math.radians(lat2)
    a = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(math.radians(lon2 - lon1) / 2) ** 2
    return 2 * EARTH_RADIUS_M * math.asin(math.sqrt(a))


def upload_fence(c, items):
    """Uploads (command, param1, lat, lon) items as the fence list through the Client `c`;
    the final MISSION_ACK's result."""
    c.m.mav.mission_count_send(1, 1, len(items), ML.MAV_MISSION_TYPE_FENCE)
    while True:
        msg = c.pump(3.0, lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"))
        assert msg is not None, "the upload stalled"
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        command, param1, lat, lon = items[msg.seq]
        c.m.mav.mission_item_int_send(
            1, 1, msg.seq, ML.MAV_FRAME_GLOBAL, command, 0, 0, param1, 0, 0, 0,
            round(lat * 1e7), round(lon * 1e7), 0.0, ML.MAV_MISSION_TYPE_FENCE,
        )


def test_pymavlink_leaving_the_fence_in_auto_hands_the_aircraft_to_the_pilot(scenario_gateway):
    g = scenario_gateway('rc_switch = "auto"\n')
    c = client(g)
    c.wait_healthy()
    pos = c.pump(3.0, lambda m: m.get_type() == "GLOBAL_POSITION_INT")
    lat, lon = pos.lat * 1e-7, pos.lon * 1e-7

    # A polygon of 4 vertices with 3 sent cannot be checked: refused, naming the item.
    vertex = ML.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    assert upload_fence(c, [(vertex, 4, lat, lon)] * 3) == ML.MAV_MISSION_INVALID_PARAM1
    c.wait_text("Fence refused, item 0: 3 of 4 vertices", 2.0)

    # A 150 m circle about where the aircraft is: inside, Auto is granted.
    radius_m = 150.0
    assert upload_fence(c, [(ML.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, radius_m, lat, lon)]) == ML.MAV_MISSION_ACCEPTED
    engage_auto(c)
    status = c.pump(3.0, lambda m: m.get_type() == "FENCE_STATUS")
    assert status is not None and status.breach_status == 0 and status.breach_count == 0, status

    # Flying on at 25 m/s it leaves the circle within seconds: the pilot has it at once.
    c.wait_text("Geofence breach: fence zone at item 0", 20.0)
    out = c.last["GLOBAL_POSITION_INT"]
    d = distance_m(lat, lon, out.lat * 1e-7, out.lon * 1e-7)
    assert radius_m - 10.0 < d < radius_m + 30.0, d
    c.wait_text("MANUAL: geofence (breach or no position)", 2.0)
    assert c.wait_mode(MANUAL) is not None, "HEARTBEAT never showed MANUAL"
    status = c.pump(3.0, lambda m: m.get_type() == "FENCE_STATUS" and m.breach_status == 1)
    assert status is not None, c.last.get("FENCE_STATUS")
    assert status.breach_count == 1 and status.breach_type == ML.FENCE_BREACH_BOUNDARY, status
    sys_status = c.pump(3.0, lambda m: m.get_type() == "SYS_STATUS")
    assert sys_status.onboard_control_sensors_present & GEOFENCE
    assert sys_status.onboard_control_sensors_enabled & GEOFENCE
    assert not sys_status.onboard_control_sensors_health & GEOFENCE
    assert sys_status.errors_count1 & (1 << 7), "gate (f) closed"

    # Outside, Auto is refused; with the fence disabled it is granted again.
    assert c.set_mode(AUTO) == ML.MAV_RESULT_DENIED
    c.wait_text("AUTO denied: geofence (breach or no position)", 2.0)
    assert c.command_long(ML.MAV_CMD_DO_FENCE_ENABLE, 0) == ML.MAV_RESULT_ACCEPTED
    c.wait_text("Geofence disabled", 2.0)
    assert c.set_mode(AUTO) == ML.MAV_RESULT_ACCEPTED, [t for _, t in c.texts]
    assert c.wait_mode(AUTO) is not None


def test_mavproxy_fence_load_reports_the_breach_and_switches_the_fence(binaries, tmp_path):
    # MAVProxy listens where the vehicle sends (a udp-client endpoint), beside the
    # udp-server endpoint of a pymavlink client that checks what the vehicle holds.
    port = free_port()
    g = Gateway(binaries["gateway"], tmp_path)
    g.config.write_text(
        g.config.read_text()
        + f'\n[[mavlink.endpoints]]\nkind = "udp-client"\naddress = "127.0.0.1:{port}"\n'
    )
    g.start()
    m = g.udp_client()
    pos = recv(m, "GLOBAL_POSITION_INT", timeout=10)
    assert pos is not None
    # A 200 m square 3 km north of the aircraft, in MAVProxy's plain fence format: the return
    # point, the vertices, the first vertex again to close it.
    lat, lon = offset(pos.lat * 1e-7, pos.lon * 1e-7, 0.0, 3000.0)
    corners = [offset(lat, lon, e, n) for e, n in ((-100, -100), (100, -100), (100, 100), (-100, 100))]
    fence_file = tmp_path / "fence.txt"
    fence_file.write_text("".join(f"{a:.7f} {b:.7f}\n" for a, b in [(lat, lon), *corners, corners[0]]))

    mp = MavProxy(f"udpin:127.0.0.1:{port}", tmp_path / "mavproxy-fence")
    try:
        mp.wait_for("Detected vehicle 1:1", timeout=60)
        mp.wait_for("Received", timeout=30)  # the parameters
        mp.command(f"fence load {fence_file}")
        # MAVProxy's fence module reads SYS_STATUS's geofence bits.
        mp.wait_for_all(["fence present", "fence enabled", "fence breach"], timeout=15)
        stored = []
        m.mav.mission_request_list_send(1, 1, ML.MAV_MISSION_TYPE_FENCE)
        count = recv(m, "MISSION_COUNT", timeout=3)
        for seq in range(count.count):
            m.mav.mission_request_int_send(1, 1, seq, ML.MAV_MISSION_TYPE_FENCE)
            stored.append(recv(m, "MISSION_ITEM_INT", timeout=3, cond=lambda i, s=seq: i.seq == s))
        m.mav.mission_ack_send(1, 1, 0, ML.MAV_MISSION_TYPE_FENCE)
        assert [i.command for i in stored] == [ML.MAV_CMD_NAV_FENCE_RETURN_POINT] + [
            ML.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
        ] * 4, stored
        status = recv(m, "FENCE_STATUS", timeout=3, cond=lambda s: s.breach_status == 1)
        assert status is not None and status.breach_count == 1
        mp.command("fence disable")
        mp.wait_for_all(["DO_FENCE_ENABLE: ACCEPTED", "fence disabled", "fence OK"], timeout=10)
        mp.command("fence enable")
        mp.wait_for_all(["DO_FENCE_ENABLE: ACCEPTED", "fence enabled", "fence breach"], timeout=10)
        status = recv(m, "FENCE_STATUS", timeout=3, cond=lambda s: s.breach_count == 2)
        assert status is not None and status.breach_status == 1
    finally:
        mp.stop()
        g.stop()


def test_mavsdk_geofence_upload_is_enforced_downloaded_and_cleared(make_stack):
    from mavsdk_grpc.geofence import Circle, FenceType, GeofenceData, Point, Polygon

    g, server = make_stack()
    m = g.udp_client()
    pos = recv(m, "GLOBAL_POSITION_INT", timeout=10)
    lat, lon = pos.lat * 1e-7, pos.lon * 1e-7
    # Inside a 4 km square, and inside a 300 m exclusion circle about the aircraft.
    corners = [offset(lat, lon, e, n) for e, n in ((-2000, -2000), (2000, -2000), (2000, 2000), (-2000, 2000))]
    data = GeofenceData(
        [Polygon([Point(a, b) for a, b in corners], FenceType.INCLUSION)],
        [Circle(Point(lat, lon), 300.0, FenceType.EXCLUSION)],
    )

    async def body():
        drone = await connect(server)
        await drone.geofence.upload_geofence(data)
        down = await drone.geofence.download_geofence()
        breach = await asyncio.to_thread(
            recv, m, "FENCE_STATUS", 5.0, lambda s: s.breach_status == 1
        )
        await drone.geofence.clear_geofence()
        return down, breach

    down, breach = run(body())
    assert breach is not None and breach.breach_type == ML.FENCE_BREACH_BOUNDARY, breach
    assert len(down.polygons) == 1 and len(down.circles) == 1, down
    assert down.polygons[0].fence_type == FenceType.INCLUSION
    got = [(p.latitude_deg, p.longitude_deg) for p in down.polygons[0].points]
    assert all(abs(a - x) < 1e-6 and abs(b - y) < 1e-6 for (a, b), (x, y) in zip(got, corners)), got
    assert down.circles[0].fence_type == FenceType.EXCLUSION and down.circles[0].radius == 300.0
    # Cleared: no fence in SYS_STATUS, no FENCE_STATUS.
    deadline = time.time() + 5
    while True:
        s = recv(m, "SYS_STATUS", timeout=3)
        if not s.onboard_control_sensors_present & GEOFENCE:
            break
        assert time.time() < deadline, s
    assert recv(m, "FENCE_STATUS", timeout=2.5) is None
