"""Tutorial: a scripted test mission, as a user of the gateway writes one with pymavlink.

The README's tutorial walks through this file. It runs against the embedded simulated head;
against a real aircraft only the connection string changes (and the safety pilot flips the
switch instead of the scenario).

1. Connect and wait for the vehicle's HEARTBEAT; keep sending our own HEARTBEAT at 1 Hz
   (the gateway's selector only allows Auto while its controlling client is alive).
2. Check health: SYS_STATUS says every sensor the head has is present, enabled and healthy.
3. Upload a mission (three waypoints) and read it back, and arm: a disarmed vehicle holds
   its throttle at the minimum, as ArduPilot does.
4. Wait for the pilot: ask for AUTO; while the safety pilot's switch is at Manual the gateway
   refuses (COMMAND_ACK DENIED) and its STATUSTEXT names the closed gate.
5. In Auto, command the elevator (SET_ACTUATOR_CONTROL_TARGET, 20 Hz: in Auto the gateway falls
   back to Manual if commands stop) and watch SERVO_OUTPUT_RAW and the aircraft's pitch respond.
6. Hand back to MANUAL, check the pilot's inputs drive the outputs again, and disarm: refused
   while flying, so with the force code (the simulated aircraft never lands).
"""

import math
import threading
import time

from pymavlink import mavutil

from conftest import outputs_follow_the_receiver, recv

ML = mavutil.mavlink

# The simulated safety pilot flips the switch to Auto 6 s after start.
SCENARIO = """
[head.sim.scenario]
flight = "circuit"
rc_switch = "manual"
[[head.sim.scenario.event]]
at_s = 6.0
rc_switch = "auto"
"""

HEAD_SENSORS = (
    ML.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | ML.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | ML.MAV_SYS_STATUS_SENSOR_3D_MAG
    | ML.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | ML.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | ML.MAV_SYS_STATUS_SENSOR_GPS
    | ML.MAV_SYS_STATUS_AHRS
)


class Heartbeat(threading.Thread):
    """Our GCS heartbeat at 1 Hz for as long as the script runs."""

    def __init__(self, m):
        super().__init__(daemon=True)
        self.m = m
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            self.m.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.stop.wait(1.0)


class Controls(threading.Thread):
    """SET_ACTUATOR_CONTROL_TARGET at 20 Hz: controls 0 roll, 1 pitch, 2 yaw (-1..1 around
    the trims), 3 throttle (0..1) to outputs 1, 2, 4 and 3 (aileron, elevator, rudder,
    throttle)."""

    def __init__(self, m):
        super().__init__(daemon=True)
        self.m = m
        self.elevator = 0.0
        self.throttle = 0.6
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            self.m.mav.set_actuator_control_target_send(
                int(time.time() * 1e6), 0, 1, 1, [0.0, self.elevator, 0.0, self.throttle, 0, 0, 0, 0]
            )
            self.stop.wait(0.05)


def upload_mission(m, waypoints):
    """The mission protocol, client side: MISSION_COUNT, then each item the vehicle asks for."""
    m.mav.mission_count_send(1, 1, len(waypoints), ML.MAV_MISSION_TYPE_MISSION)
    while True:
        msg = recv(m, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout=3.0)
        assert msg is not None, "vehicle stopped asking for items"
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        lat, lon, alt = waypoints[msg.seq]
        m.mav.mission_item_int_send(
            1, 1, msg.seq, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, ML.MAV_CMD_NAV_WAYPOINT,
            0, 1, 0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), alt, ML.MAV_MISSION_TYPE_MISSION,
        )


def download_mission(m):
    m.mav.mission_request_list_send(1, 1, ML.MAV_MISSION_TYPE_MISSION)
    count = recv(m, "MISSION_COUNT").count
    items = []
    for seq in range(count):
        m.mav.mission_request_int_send(1, 1, seq, ML.MAV_MISSION_TYPE_MISSION)
        items.append(recv(m, "MISSION_ITEM_INT", cond=lambda i, s=seq: i.seq == s))
    m.mav.mission_ack_send(1, 1, ML.MAV_MISSION_ACCEPTED, ML.MAV_MISSION_TYPE_MISSION)
    return [(i.x / 1e7, i.y / 1e7, i.z) for i in items]


def request_mode(m, name):
    """pymavlink's set_mode (DO_SET_MODE with ArduPlane numbers); returns (ACK result, texts)."""
    texts = []
    m.set_mode(name)
    deadline = time.time() + 2.0
    while time.time() < deadline:
        msg = recv(m, ["COMMAND_ACK", "STATUSTEXT"], timeout=deadline - time.time())
        if msg is None:
            break
        if msg.get_type() == "STATUSTEXT":
            texts.append(msg.text)
        elif msg.command == ML.MAV_CMD_DO_SET_MODE:
            # The reason follows the ACK in the same poll: pick it up.
            more = recv(m, "STATUSTEXT", timeout=0.3)
            if more is not None:
                texts.append(more.text)
            return msg.result, texts
    raise AssertionError(f"no COMMAND_ACK for set_mode({name})")


def pitch_deg(m, seconds):
    """Mean pitch over `seconds`."""
    values = []
    deadline = time.time() + seconds
    while time.time() < deadline:
        a = recv(m, "ATTITUDE", timeout=0.5)
        if a is not None:
            values.append(math.degrees(a.pitch))
    return sum(values) / len(values)


def test_tutorial_scripted_mission(gateway):
    g = gateway(extra_toml=SCENARIO)

    # 1. Connect.
    m = g.udp_client()
    beat = Heartbeat(m)
    beat.start()
    try:
        hb = recv(m, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1)
        assert hb is not None
        m.target_system, m.target_component = 1, 1
        assert recv(m, "HEARTBEAT", cond=lambda h: m.flightmode == "MANUAL") is not None

        # 2. Health.
        time.sleep(2.0)  # the filter converges and the GPS gets its fix
        status = recv(m, "SYS_STATUS")
        for field in ("onboard_control_sensors_present", "onboard_control_sensors_enabled",
                      "onboard_control_sensors_health"):
            bits = getattr(status, field)
            assert bits & HEAD_SENSORS == HEAD_SENSORS, f"{field}: {bits:#x}"

        # 3. Mission.
        wps = [(-19.85, -43.95, 120.0), (-19.86, -43.96, 120.0), (-19.86, -43.94, 150.0)]
        assert upload_mission(m, wps) == ML.MAV_MISSION_ACCEPTED
        back = download_mission(m)
        assert [(round(a, 5), round(b, 5), c) for a, b, c in back] == wps
        m.arducopter_arm()  # COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM, param1 = 1
        armed = recv(m, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1 and m.motors_armed())
        assert armed is not None, "never armed"

        # 4. Wait for the pilot's switch: Auto is refused until then, and the gateway says why.
        result, texts = request_mode(m, "AUTO")
        assert result == ML.MAV_RESULT_DENIED
        assert any("switch" in t.lower() for t in texts), texts
        deadline = time.time() + 15.0
        while result != ML.MAV_RESULT_ACCEPTED:
            assert time.time() < deadline, "the pilot never allowed Auto"
            time.sleep(0.5)
            result, texts = request_mode(m, "AUTO")

        # 5. In Auto: fly the elevator and watch the aircraft. The command stream starts at
        # once and never pauses: 500 ms without one and the gateway falls back to Manual.
        controls = Controls(m)
        controls.start()
        try:
            time.sleep(1.0)
            assert recv(m, "HEARTBEAT", cond=lambda h: m.flightmode == "AUTO", timeout=2.0) is not None
            level = pitch_deg(m, 0.5)
            controls.elevator = -0.5  # trailing edge up
            servo = recv(m, "SERVO_OUTPUT_RAW", cond=lambda s: s.servo2_raw < 1400, timeout=2.0)
            assert servo is not None, "the elevator command never reached output 2"
            # Throttle 0.6 of ACT3's 1000..2000 us (armed), the rudder (output 4) at its trim.
            assert (servo.servo3_raw, servo.servo4_raw) == (1600, 1500), servo
            time.sleep(1.5)
            nose_up = pitch_deg(m, 1.0)
            assert nose_up - level > 5.0, (level, nose_up)  # the nose rises
            assert m.flightmode == "AUTO"

            # 6. Back to the pilot (asked while the commands still stream).
            result, _ = request_mode(m, "MANUAL")
            assert result == ML.MAV_RESULT_ACCEPTED
        finally:
            controls.stop.set()
        assert recv(m, "HEARTBEAT", cond=lambda h: m.flightmode == "MANUAL", timeout=2.0) is not None
        # Outputs 1-4 follow the pilot: in each head cycle SERVO_OUTPUT_RAW (what the head
        # drives) equals RC_CHANNELS (what its receiver reads).
        outputs_follow_the_receiver(
            lambda t: recv(m, ["SERVO_OUTPUT_RAW", "RC_CHANNELS"], timeout=t), [1, 2, 3, 4]
        )
        # Still flying: a disarm is refused (FAILED, and a STATUSTEXT says why) until the pilot
        # has landed, as ArduPlane and PX4 refuse it. Only the force code (param2 21196)
        # disarms in flight: here, because the simulated aircraft never lands.
        m.arducopter_disarm()  # COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM, param1 = 0
        ack = recv(m, "COMMAND_ACK", cond=lambda a: a.command == ML.MAV_CMD_COMPONENT_ARM_DISARM)
        assert ack is not None and ack.result == ML.MAV_RESULT_FAILED
        why = recv(m, "STATUSTEXT", cond=lambda t: t.text.startswith("Disarm refused"))
        assert why is not None and why.text == "Disarm refused: in flight (force: param2 21196)"
        assert m.motors_armed()
        m.mav.command_long_send(
            m.target_system, m.target_component, ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0
        )
        disarmed = recv(m, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1 and not m.motors_armed())
        assert disarmed is not None, "never disarmed"
    finally:
        beat.stop.set()
