"""The manual/auto selector, mode and actuator commands and the 50 Hz timing, end to end:
pymavlink against the release gateway flying scripted scenarios of the simulated head.

Every test writes its scenario to a file and starts the gateway with `--scenario FILE`
(the sensorhead-sim path is covered by test_scenario_keys_in_sensorhead_sim). Scenario times are
simulated seconds from the head's start, which is the gateway's start within a few ms; the
tests never rely on that offset for a bound: each bound is measured between two messages the
gateway sends (the head's own scenario note, "Sim: ..." as STATUSTEXT, and the fallback).
"""

import os
import statistics
import subprocess
import time

import pytest
from pymavlink import mavutil

from conftest import (
    Gateway,
    free_port,
    gcs_heartbeat,
    outputs_follow_the_receiver,
    recv,
    require_signing,
)

ML = mavutil.mavlink
MANUAL, AUTO = 0, 10  # ArduPlane numbers (the gateway's default mode_numbering)

BASE_SCENARIO = """
flight = "circuit"
seed = 3
utc_start_unix_s = 1700000000
"""


class ScenarioGateway(Gateway):
    """A gateway started with `--scenario FILE`."""

    def __init__(self, binary, workdir, scenario, **kw):
        super().__init__(binary, workdir, **kw)
        self.scenario = self.workdir / f"scenario-{self.udp_port}.toml"
        self.scenario.write_text(scenario)

    def start(self):
        self.started_at = time.time()
        self.log = open(self.log_path, "w")
        env = dict(os.environ, RUST_LOG=os.environ.get("GATEWAY_TEST_LOG", "info"), NO_COLOR="1")
        self.proc = subprocess.Popen(
            [str(self.binary), "--config", str(self.config), "--scenario", str(self.scenario)],
            stdout=self.log,
            stderr=subprocess.STDOUT,
            env=env,
        )
        deadline = time.time() + 20
        while time.time() < deadline:
            assert self.proc.poll() is None, self.read_log()
            if "gateway running" in self.read_log():
                return self
            time.sleep(0.05)
        raise AssertionError("gateway did not start:\n" + self.read_log())


@pytest.fixture
def scenario_gateway(binaries, tmp_path):
    started = []

    def make(scenario, **kw):
        g = ScenarioGateway(binaries["gateway"], tmp_path, BASE_SCENARIO + scenario, **kw).start()
        started.append(g)
        return g

    yield make
    for g in started:
        g.stop()


class Client:
    """A pymavlink GCS that heartbeats at 1 Hz and (optionally) streams an actuator command
    at 20 Hz while it waits, and remembers every message it saw."""

    def __init__(self, m):
        self.m = m
        self.heartbeats = True
        self.command = None  # callable sending one actuator command
        self.last_hb = 0.0
        self.last_cmd = 0.0
        self.texts = []  # (arrival time, text)
        self.chunks = {}  # STATUSTEXT id (not 0) -> {chunk_seq: text}
        self.last = {}  # type -> latest message

    def _tick(self):
        now = time.time()
        if self.heartbeats and now - self.last_hb >= 1.0:
            gcs_heartbeat(self.m)
            self.last_hb = now
        if self.command is not None and now - self.last_cmd >= 0.05:
            self.command()
            self.last_cmd = now

    def pump(self, seconds, until=None):
        """Receive for up to `seconds`; returns the first message satisfying `until`."""
        deadline = time.time() + seconds
        while time.time() < deadline:
            self._tick()
            msg = self.m.recv_match(blocking=True, timeout=0.02)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if msg.get_srcSystem() != 1:
                continue
            self.last[msg.get_type()] = msg
            if msg.get_type() == "STATUSTEXT":
                self.texts.append((time.time(), msg.text))
                if msg.id != 0:
                    self.chunks.setdefault(msg.id, {})[msg.chunk_seq] = msg.text
            if until is not None and until(msg):
                return msg
        return None

    def text_time(self, fragment):
        for t, text in self.texts:
            if fragment in text:
                return t
        return None

    def fallbacks(self, why):
        """Arrival times of the "MANUAL: ..." fallbacks that name `why`."""
        return [t for t, text in self.texts if text.startswith("MANUAL: ") and why in text]

    def wait_text(self, fragment, seconds):
        if self.text_time(fragment) is not None:
            return self.text_time(fragment)
        msg = self.pump(seconds, lambda m: m.get_type() == "STATUSTEXT" and fragment in m.text)
        assert msg is not None, f"no STATUSTEXT with {fragment!r}; got {[t for _, t in self.texts]}"
        return self.text_time(fragment)

    def command_long(self, command, *params, timeout=3.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.m.mav.command_long_send(1, 1, command, 0, *p)
        ack = self.pump(timeout, lambda m: m.get_type() == "COMMAND_ACK" and m.command == command)
        assert ack is not None, f"no COMMAND_ACK for {command}"
        return ack.result

    def set_mode(self, custom_mode):
        return self.command_long(ML.MAV_CMD_DO_SET_MODE, 1, custom_mode)

    def wait_mode(self, custom_mode, seconds=3.0):
        hb = self.pump(
            seconds,
            lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == custom_mode,
        )
        return hb

    def wait_healthy(self, seconds=20.0):
        """Until SYS_STATUS says the attitude is healthy and every gate but (b) can open."""
        msg = self.pump(
            seconds,
            lambda m: m.get_type() == "SYS_STATUS"
            and m.onboard_control_sensors_health & ML.MAV_SYS_STATUS_AHRS
            and not m.errors_count1 & 0b1_1001,  # head heartbeat, controller, attitude gates
        )
        assert msg is not None, f"never healthy: {self.last.get('SYS_STATUS')}"

    def outputs_and_rc(self, seconds):
        """The next SERVO_OUTPUT_RAW or RC_CHANNELS within `seconds`, pumping meanwhile."""
        return self.pump(seconds, lambda m: m.get_type() in ("SERVO_OUTPUT_RAW", "RC_CHANNELS"))

    def servo(self, n):
        s = self.pump(2.0, lambda m: m.get_type() == "SERVO_OUTPUT_RAW")
        assert s is not None
        return getattr(s, f"servo{n}_raw")


def elevator_command(m, us):
    return lambda: m.mav.command_long_send(1, 1, ML.MAV_CMD_DO_SET_SERVO, 0, 2, us, 0, 0, 0, 0, 0)


def control_target(m, pitch):
    controls = [float("nan")] * 8
    controls[1] = pitch
    return lambda: m.mav.set_actuator_control_target_send(0, 0, 1, 1, controls)


def client(g):
    c = Client(g.udp_client())
    c.last_hb = time.time()
    return c


def engage_auto(c):
    """Auto with an actuator command streaming (the actuator timeout stays quiet)."""
    c.wait_healthy()
    c.command = control_target(c.m, 0.0)
    c.pump(0.3)
    assert c.set_mode(AUTO) == ML.MAV_RESULT_ACCEPTED, [t for _, t in c.texts]
    assert c.wait_mode(AUTO) is not None, "HEARTBEAT never showed AUTO"


# --- Table 3.3 ---------------------------------------------------------------------------------


def test_table_3_3_heartbeat_alive_switch_manual_is_manual(scenario_gateway):
    g = scenario_gateway('rc_switch = "manual"\n')
    c = client(g)
    c.wait_healthy()
    assert c.set_mode(AUTO) == ML.MAV_RESULT_DENIED
    c.wait_text("AUTO denied: RC switch in MANUAL", 2.0)
    assert c.wait_mode(MANUAL) is not None
    # Outputs 1-4 are the RC receiver's (the pilot's), frame by frame.
    outputs_follow_the_receiver(c.outputs_and_rc, [1, 2, 3, 4], count=5)


def test_table_3_3_heartbeat_alive_switch_auto_is_auto(scenario_gateway):
    g = scenario_gateway('rc_switch = "auto"\n')
    c = client(g)
    engage_auto(c)
    assert c.m.flightmode == "AUTO"
    c.wait_text("selector: AUTO", 2.0)


def test_pymavlink_set_mode_auto_and_mission_start(scenario_gateway):
    """pymavlink's `set_mode_auto()` sends MAV_CMD_MISSION_START (ArduPilot's way into AUTO):
    the same Auto request as DO_SET_MODE's; a first item, when stored, becomes current."""
    g = scenario_gateway('rc_switch = "auto"\n')
    c = client(g)
    c.wait_healthy()
    m = c.m
    waypoints = [(38.70 + i * 0.001, -9.10, 100.0) for i in range(3)]
    m.mav.mission_count_send(1, 1, len(waypoints), ML.MAV_MISSION_TYPE_MISSION)
    for _ in waypoints:
        req = c.pump(3.0, lambda x: x.get_type() == "MISSION_REQUEST_INT")
        assert req is not None, "no MISSION_REQUEST_INT"
        lat, lon, alt = waypoints[req.seq]
        m.mav.mission_item_int_send(
            1, 1, req.seq, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, ML.MAV_CMD_NAV_WAYPOINT,
            0, 1, 0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), alt, ML.MAV_MISSION_TYPE_MISSION,
        )
    ack = c.pump(3.0, lambda x: x.get_type() == "MISSION_ACK")
    assert ack is not None and ack.type == ML.MAV_MISSION_ACCEPTED
    # An item that is not stored: refused, and the head stays in Manual.
    assert c.command_long(ML.MAV_CMD_MISSION_START, 7) == ML.MAV_RESULT_DENIED
    c.wait_text("Mission start refused: no item 7", 2.0)
    assert c.wait_mode(MANUAL) is not None
    c.command = control_target(m, 0.0)
    c.pump(0.3)
    m.set_mode_auto()
    ack = c.pump(3.0, lambda x: x.get_type() == "COMMAND_ACK" and x.command == ML.MAV_CMD_MISSION_START)
    assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED, [t for _, t in c.texts]
    assert c.wait_mode(AUTO) is not None, "HEARTBEAT never showed AUTO"
    assert c.command_long(ML.MAV_CMD_MISSION_START, 2) == ML.MAV_RESULT_ACCEPTED
    cur = c.pump(3.0, lambda x: x.get_type() == "MISSION_CURRENT" and x.seq == 2)
    assert cur is not None, "MISSION_CURRENT never showed item 2"
    assert c.set_mode(MANUAL) == ML.MAV_RESULT_ACCEPTED
    assert c.wait_mode(MANUAL) is not None


@pytest.mark.parametrize("switch", ["manual", "auto"])
def test_table_3_3_heartbeat_stalled_is_manual(scenario_gateway, switch):
    g = scenario_gateway(f'rc_switch = "{switch}"\n[[event]]\nat_s = 0.5\ndsp = "stalled"\n')
    c = client(g)
    c.wait_text("DSP Stalled", 5.0)
    c.pump(1.0)
    assert c.set_mode(AUTO) == ML.MAV_RESULT_DENIED
    c.wait_text("AUTO denied: head heartbeat lost", 2.0)
    assert c.wait_mode(MANUAL) is not None
    assert c.m.flightmode == "MANUAL"


# --- each gate's loss --------------------------------------------------------------------------

# (scenario event at 12 s, the head's own note, the gate's words, bound in s from note to
# fallback). A lost RC signal also reads as the switch in Manual (no pulse on its channel):
# the text names both gates.
GATE_LOSSES = [
    ('dsp = "stalled"', "DSP Stalled", "head heartbeat lost", 0.5, 0),
    ('link = "down"', "head link Down", "head heartbeat lost", 0.5, 0),
    ('rc_switch = "manual"', "RC switch to Manual", "RC switch in MANUAL", 0.3, 1),
    ('rc_signal = "lost"', "RC signal Lost", "RC signal lost", 0.3, 2),
    ('gyro = "lost"', "gyro Lost", "attitude unhealthy", 0.3, 4),
]
# errors_count1 bits (README "Selector and actuators"): 0 head heartbeat, 1 RC switch, 2 RC
# signal, 3 controller, 4 attitude, 5 actuator commands.


def auto_at_the_event(c, g, note, why, seconds=20.0, event_at=None):
    """Engages Auto and waits for the scenario's `note`; returns its arrival time.

    A fallback to Manual that comes before the note and does not name `why` is the selector
    doing its job for another reason: a loaded host (CI) can hold a head frame past gate
    (a)'s 100 ms or the test's own actuator stream past the 500 ms timeout. Such a run says
    nothing about the event, so Auto is engaged again (and the fallback reported), as long as
    the note has not come yet. So is one that names `why` while the time is more than a second
    before `event_at` (the event's wall time, from the gateway's start; used for this only,
    never for a bound)."""
    engage_auto(c)
    return stay_in_auto_until(c, g, note, why, seconds, event_at)


def stay_in_auto_until(c, g, note, why, seconds=20.0, event_at=None):
    """Waits for the scenario's `note` as `auto_at_the_event` does, without engaging first."""
    deadline = time.time() + seconds
    seen = len(c.texts)
    while c.text_time(note) is None:
        assert time.time() < deadline, f"no {note!r} in {seconds} s:\n" + texts_and_log(c, g)
        c.pump(0.1, lambda m: m.get_type() == "STATUSTEXT")
        for t, text in c.texts[seen:]:
            unrelated = why not in text or (event_at is not None and t < event_at - 1.0)
            if text.startswith("MANUAL: ") and unrelated and c.text_time(note) is None:
                print(f"fell to Manual before the event ({text!r}): engaging Auto again")
                engage_auto(c)
        seen = len(c.texts)
    return c.text_time(note)


def texts_and_log(c, g):
    """Every STATUSTEXT the client saw and the gateway's warnings, one per line."""
    t0 = c.texts[0][0] if c.texts else 0.0
    lines = [f"  {t - t0:7.3f} s  {text}" for t, text in c.texts]
    warnings = [line for line in g.read_log().splitlines() if " WARN " in line or "ERROR" in line]
    return "\n".join(["STATUSTEXT:"] + lines + ["gateway warnings:"] + warnings[-30:])


@pytest.mark.parametrize(
    "event,note,why,bound_s,bit", GATE_LOSSES, ids=[g[1] for g in GATE_LOSSES]
)
def test_each_gate_loss_drops_to_manual_within_its_bound(
    scenario_gateway, event, note, why, bound_s, bit
):
    g = scenario_gateway(f'rc_switch = "auto"\n[[event]]\nat_s = 12.0\n{event}\n')
    c = client(g)
    t_note = auto_at_the_event(c, g, note, why, event_at=g.started_at + 12.0)
    # The fallback names the event's gate. It may come just before the note (the two travel
    # different paths through the gateway), not long before: Auto was in force at the event.
    recent = lambda: [t for t in c.fallbacks(why) if t >= t_note - 0.1]  # noqa: E731
    deadline = time.time() + 3.0
    while not recent() and time.time() < deadline:
        c.pump(0.05, lambda m: m.get_type() == "STATUSTEXT")
    assert recent(), f"no 'MANUAL: ...{why}...' after {note!r}\n" + texts_and_log(c, g)
    assert not [t for t in c.fallbacks(why) if t_note - 1.0 < t < t_note - 0.1], texts_and_log(c, g)
    fell = recent()[0]
    assert fell - t_note <= bound_s, f"{why}: {fell - t_note:.3f} s after {note}"
    assert c.wait_mode(MANUAL) is not None
    # SYS_STATUS names the closed gate in errors_count1: its own bit.
    s = c.pump(3.0, lambda m: m.get_type() == "SYS_STATUS" and m.errors_count1 & (1 << bit))
    assert s is not None, c.last.get("SYS_STATUS")
    # Auto is refused now, naming the same gate.
    c.pump(0.5)
    assert c.set_mode(AUTO) == ML.MAV_RESULT_DENIED
    c.pump(0.5)
    assert any(t.startswith("AUTO denied: ") and why in t for _, t in c.texts), texts_and_log(c, g)


def test_a_switch_read_from_an_rc_input_keeps_its_reading_inside_the_hysteresis_band(
    scenario_gateway,
):
    """`selector.rc_switch_channel = 4`: the gateway reads the pilot's switch from RC input 4
    (threshold 1500 us, band 1450-1550 us). The head's own switch line stays in Auto throughout,
    so every Manual here is the gateway's reading of the pulse."""
    steps = [(12.0, 1530), (13.5, 1460), (15.0, 1440), (17.0, 1540), (19.0, 1560)]
    events = "".join(f"[[event]]\nat_s = {t}\nrc_switch_us = {us}\n" for t, us in steps)
    g = scenario_gateway(
        'rc_switch = "auto"\nrc_switch_channel = 4\n' + events,
        extra_toml="[selector]\nrc_switch_channel = 4\n",
    )
    c = client(g)
    why = "RC switch in MANUAL"
    # Auto at 2000 us, kept at 1530 and 1460 (inside the band, coming from Auto).
    auto_at_the_event(c, g, "RC switch pulse 1530 us", why)
    stay_in_auto_until(c, g, "RC switch pulse 1460 us", why)
    t_1440 = stay_in_auto_until(c, g, "RC switch pulse 1440 us", why)
    # The fallback may arrive just before the note (they take different paths).
    assert [t for t in c.fallbacks(why) if t < t_1440 - 0.1] == [], texts_and_log(c, g)
    c.pump(0.5)
    assert c.fallbacks(why), "no fallback at 1440 us\n" + texts_and_log(c, g)
    assert c.fallbacks(why)[0] - t_1440 <= 0.3, texts_and_log(c, g)
    # Manual below the band: Auto refused, and still refused at 1540 (inside the band, coming
    # from Manual), though the head's line says Auto.
    assert c.set_mode(AUTO) == ML.MAV_RESULT_DENIED
    c.wait_text(f"AUTO denied: {why}", 2.0)
    c.wait_text("RC switch pulse 1540 us", 5.0)
    c.pump(0.3)
    assert c.set_mode(AUTO) == ML.MAV_RESULT_DENIED, texts_and_log(c, g)
    assert c.m.flightmode == "MANUAL"
    # Above the band: Auto again.
    c.wait_text("RC switch pulse 1560 us", 5.0)
    c.pump(0.3)
    engage_auto(c)


def test_losing_the_controllers_heartbeat_in_auto_falls_to_manual(scenario_gateway):
    # Gate (c) alone is under test: gate (a) gets 500 ms instead of 100 ms, so a stall of a
    # loaded CI machine cannot fall to Manual first (it did once: "head heartbeat lost").
    g = scenario_gateway('rc_switch = "auto"\n', extra_toml="[selector]\nhead_heartbeat_cycles = 25\n")
    c = client(g)
    engage_auto(c)
    c.pump(1.2)
    c.heartbeats = False
    t_last = c.last_hb
    t_fell = c.wait_text("MANUAL: no GCS/controller heartbeat", 6.0)
    # controller_timeout_ms = 3000 by default.
    assert 2.8 <= t_fell - t_last <= 3.8, f"{t_fell - t_last:.2f} s after the last heartbeat"
    assert c.wait_mode(MANUAL) is not None


def test_a_signed_controller_is_not_kept_in_auto_by_unsigned_heartbeats_with_its_ids(
    scenario_gateway, tmp_path
):
    """Auto taken by a signed request over a `require` endpoint: when the controller falls
    silent, an unsigned station with the same default ids (255/190, a second QGroundControl,
    or a forger) heartbeating on the same endpoint does not hold gate (c) open."""
    key = bytes(range(1, 33))
    extra_toml, endpoints, port = require_signing(tmp_path, key)
    g = scenario_gateway('rc_switch = "auto"\n', extra_toml=extra_toml, endpoints=endpoints)

    def station():
        return mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=190, dialect="development"
        )

    signed = station()
    signed.setup_signing(key, sign_outgoing=True)
    gcs_heartbeat(signed)
    c = Client(signed)
    c.last_hb = time.time()
    engage_auto(c)
    c.wait_text("AUTO: controlled by 255/190 (signed)", 2.0)
    twin = station()  # unsigned, same ids, same endpoint
    c.pump(1.2)
    c.heartbeats = False
    t_last = c.last_hb
    t_twin = 0.0
    deadline = time.time() + 6.0
    while time.time() < deadline and c.text_time("MANUAL: ") is None:
        if time.time() - t_twin >= 1.0:
            gcs_heartbeat(twin)
            t_twin = time.time()
        c.pump(0.1)
    t_fell = c.wait_text("MANUAL: no GCS/controller heartbeat", 0.5)
    assert 2.8 <= t_fell - t_last <= 3.8, f"{t_fell - t_last:.2f} s after the last signed heartbeat"
    assert "unsigned HEARTBEAT with the Auto controller's ids" in g.read_log()


def test_auto_refused_without_a_heartbeat_of_its_own(scenario_gateway):
    g = scenario_gateway('rc_switch = "auto"\n')
    c = client(g)
    c.wait_healthy()
    # A second client that never heartbeats asks for Auto: refused, although the first
    # client's heartbeat keeps gate (c) open for itself.
    silent = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{g.udp_port}", source_system=200, source_component=191, dialect="development"
    )
    silent.mav.command_long_send(1, 1, ML.MAV_CMD_DO_SET_MODE, 0, 1, AUTO, 0, 0, 0, 0, 0)
    ack = recv(silent, "COMMAND_ACK", timeout=3.0)
    assert ack is not None and ack.result == ML.MAV_RESULT_DENIED
    txt = recv(silent, "STATUSTEXT", timeout=2.0, cond=lambda t: "AUTO denied" in t.text)
    assert txt is not None and "no GCS/controller heartbeat" in txt.text


def test_the_selectors_bounds_cannot_be_loosened_in_auto(scenario_gateway):
    """In Auto, SEL_GCS_TMO_S (the controller's heartbeat bound) is refused with PARAM_ERROR
    PERMISSION_DENIED and a text: a 60 s bound set in flight would keep a dead script in
    control for a minute. The 3 s bound still drops it; in Manual the change is taken."""
    # Gate (a) gets 500 ms, as in the test above, so a stalled CI machine cannot fall first.
    g = scenario_gateway('rc_switch = "auto"\n', extra_toml="[selector]\nhead_heartbeat_cycles = 25\n")
    c = client(g)
    engage_auto(c)
    c.m.mav.param_set_send(1, 1, b"SEL_GCS_TMO_S", 60.0, ML.MAV_PARAM_TYPE_REAL32)
    err = c.pump(3.0, lambda x: x.get_type() == "PARAM_ERROR")
    assert err is not None and err.error == ML.MAV_PARAM_ERROR_PERMISSION_DENIED, err
    c.wait_text("SEL_GCS_TMO_S not changed in Auto", 2.0)
    c.m.mav.param_request_read_send(1, 1, b"SEL_GCS_TMO_S", -1)
    value = c.pump(2.0, lambda x: x.get_type() == "PARAM_VALUE" and x.param_id == "SEL_GCS_TMO_S")
    assert value is not None and value.param_value == 3.0, value
    # The script dies (no heartbeats; the actuator command goes on): Manual within the 3 s.
    c.heartbeats = False
    t_last = c.last_hb
    t_fell = c.wait_text("MANUAL: no GCS/controller heartbeat", 6.0)
    assert t_fell - t_last <= 3.8, f"{t_fell - t_last:.2f} s after the last heartbeat"
    c.heartbeats = True
    c.m.mav.param_set_send(1, 1, b"SEL_GCS_TMO_S", 10.0, ML.MAV_PARAM_TYPE_REAL32)
    value = c.pump(3.0, lambda x: x.get_type() == "PARAM_VALUE" and x.param_id == "SEL_GCS_TMO_S")
    assert value is not None and value.param_value == 10.0, value


# --- actuators ----------------------------------------------------------------------------------


def mean_pitch_deg(c, seconds):
    vals = []
    deadline = time.time() + seconds
    while time.time() < deadline:
        a = c.pump(0.5, lambda m: m.get_type() == "ATTITUDE")
        if a is not None:
            vals.append(a.pitch * 57.29578)
    return statistics.mean(vals)


def servo2_values(c, seconds):
    """Every output-2 pulse width SERVO_OUTPUT_RAW shows for `seconds` (what the head drives)."""
    seen = set()
    deadline = time.time() + seconds
    while time.time() < deadline:
        s = c.pump(0.3, lambda m: m.get_type() == "SERVO_OUTPUT_RAW")
        if s is not None:
            seen.add(s.servo2_raw)
    return seen


def test_actuators_refused_in_manual_accepted_in_auto_and_the_aircraft_responds(scenario_gateway):
    # The actuator timeout is not what this test is about (test_actuator_timeout_falls_back_to_manual
    # is): 2 s rides out a test client stalled on a loaded machine. CI once saw Auto gone at the
    # clamp check below, cause not recorded (the assertion now shows the last texts); a stall
    # past the 500 ms default is the likely one.
    g = scenario_gateway(
        'rc_switch = "auto"\n', extra_toml="[selector]\nactuator_timeout_ms = 2000\n"
    )
    c = client(g)
    c.wait_healthy()
    # Manual: outputs 1-4 refused (ACK DENIED) and absent from what the head drives.
    assert c.command_long(ML.MAV_CMD_DO_SET_SERVO, 2, 1111) == ML.MAV_RESULT_DENIED
    c.wait_text("Output 2 refused: MANUAL", 2.0)
    mask = [float("nan")] * 6 + [0.0]
    mask[1] = -0.778
    assert c.command_long(ML.MAV_CMD_DO_SET_ACTUATOR, *mask) == ML.MAV_RESULT_DENIED
    for _ in range(3):
        c.m.mav.rc_channels_override_send(1, 1, 0, 1111, 0, 0, 0, 0, 0, 0)
        c.m.mav.manual_control_send(1, -1000, 0, 500, 0, 0)
        c.pump(0.2)
    seen = servo2_values(c, 2.0)
    assert seen and 1111 not in seen and 1000 not in seen, seen
    # Outputs 5-8 are the gateway's in Manual too.
    assert c.command_long(ML.MAV_CMD_DO_SET_SERVO, 6, 1234) == ML.MAV_RESULT_ACCEPTED
    assert c.pump(3.0, lambda m: m.get_type() == "SERVO_OUTPUT_RAW" and m.servo6_raw == 1234)

    # Auto: nothing refused in Manual was kept for later. The controller commands the
    # elevator only, so outputs 1 and 4 are the pilot's (the head passes its receiver through
    # for an uncommanded output), not MANUAL_CONTROL's roll and yaw at 1500.
    engage_auto(c)
    outputs_follow_the_receiver(c.outputs_and_rc, [1, 4])
    # The elevator follows the command and the aircraft pitches.
    base = mean_pitch_deg(c, 1.0)
    c.command = elevator_command(c.m, 1100)  # trailing edge up: nose up
    assert c.command_long(ML.MAV_CMD_DO_SET_SERVO, 2, 1100) == ML.MAV_RESULT_ACCEPTED
    s = c.pump(3.0, lambda m: m.get_type() == "SERVO_OUTPUT_RAW" and m.servo2_raw == 1100)
    assert s is not None, f"servo2 never 1100: {c.last.get('SERVO_OUTPUT_RAW')}"
    up = mean_pitch_deg(c, 1.0)
    c.command = elevator_command(c.m, 1900)  # trailing edge down: nose down
    down_min = min(mean_pitch_deg(c, 0.5) for _ in range(3))
    assert up - base > 3.0, f"pitch {base:.1f} -> {up:.1f} deg with the elevator up"
    assert up - down_min > 6.0, f"pitch {up:.1f} -> {down_min:.1f} deg with the elevator down"
    # Clamped and said so.
    c.command = None
    r = c.command_long(ML.MAV_CMD_DO_SET_SERVO, 2, 2500)
    assert r == ML.MAV_RESULT_ACCEPTED, (r, [t for _, t in c.texts][-6:])
    c.wait_text("Output 2: 2500 us clamped to 2000", 2.0)
    # Back to Manual: the pilot's outputs again, commands refused.
    assert c.set_mode(MANUAL) == ML.MAV_RESULT_ACCEPTED
    assert c.wait_mode(MANUAL) is not None
    assert c.command_long(ML.MAV_CMD_DO_SET_SERVO, 2, 1111) == ML.MAV_RESULT_DENIED


def test_in_auto_a_second_client_cannot_move_the_flight_outputs(scenario_gateway):
    g = scenario_gateway('rc_switch = "auto"\n')
    c = client(g)
    engage_auto(c)  # c streams its actuator command (elevator at trim)
    other = Client(g.udp_client(source_system=250))
    other.last_hb = 0.0

    def both(seconds):
        # Keep the controller's command stream going (the actuator timeout is 500 ms).
        deadline = time.time() + seconds
        while time.time() < deadline:
            c.pump(0.05)
            other.pump(0.05)

    both(1.2)  # the second client heartbeats too, as any GCS would
    assert other.command_long(ML.MAV_CMD_DO_SET_SERVO, 2, 1900) == ML.MAV_RESULT_DENIED
    other.wait_text("Outputs 1-4: AUTO controlled by", 2.0)
    # The controller now streams the aileron only: its elevator stays at the trim it
    # commanded, and nothing but an accepted override would move it.
    aileron = [float("nan")] * 8
    aileron[0] = 0.0
    c.command = lambda: c.m.mav.set_actuator_control_target_send(0, 0, 1, 1, aileron)
    seen = set()
    deadline = time.time() + 1.5
    while time.time() < deadline:
        other.m.mav.rc_channels_override_send(1, 1, 0, 1900, 0, 0, 0, 0, 0, 0)
        other.pump(0.02)
        s = c.pump(0.03, lambda m: m.get_type() == "SERVO_OUTPUT_RAW")
        if s is not None:
            seen.add(s.servo2_raw)
    assert seen == {1500}, seen
    assert c.last["HEARTBEAT"].custom_mode == AUTO
    # Outputs 5-8 are open to every client; the controller still flies.
    assert other.command_long(ML.MAV_CMD_DO_SET_SERVO, 6, 1234) == ML.MAV_RESULT_ACCEPTED
    assert c.command_long(ML.MAV_CMD_DO_SET_SERVO, 2, 1600) == ML.MAV_RESULT_ACCEPTED
    # The second client asks for Auto itself: it takes control, and the first is told.
    other.command = control_target(other.m, 0.0)
    assert other.set_mode(AUTO) == ML.MAV_RESULT_ACCEPTED
    both(0.5)
    passed = [t for _, t in c.texts if t.startswith("AUTO: control passed from ")]
    assert passed and passed[0].endswith(" to 250/190"), texts_and_log(c, g)
    assert c.command_long(ML.MAV_CMD_DO_SET_SERVO, 2, 1600) == ML.MAV_RESULT_DENIED


def test_a_disarmed_vehicle_keeps_its_throttle_at_the_minimum(scenario_gateway):
    g = scenario_gateway('rc_switch = "auto"\n')
    c = client(g)
    engage_auto(c)
    armed = ML.MAV_MODE_FLAG_SAFETY_ARMED
    assert not c.last["HEARTBEAT"].base_mode & armed
    # Uncommanded (only the elevator streams): the minimum, not the pilot's throttle stick.
    for _ in range(5):
        assert c.servo(3) == 1000
    assert c.last["RC_CHANNELS"].chan3_raw != 1000, c.last["RC_CHANNELS"]
    # The controller streams 80 % throttle (output 3, ACT3 1000..2000 us) and the elevator.
    controls = [float("nan")] * 8
    controls[1], controls[3] = 0.0, 0.8
    c.command = lambda: c.m.mav.set_actuator_control_target_send(0, 0, 1, 1, controls)
    c.wait_text("Output 3: throttle held at minimum: disarmed", 2.0)
    for _ in range(10):
        assert c.servo(3) == 1000
    # Armed: the throttle comes up to the next command of the stream (at ACT_SLEW, 4000 us/s;
    # a command staged while disarmed would not start it: vehicle_selector.rs tests that).
    assert c.command_long(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ML.MAV_RESULT_ACCEPTED
    assert c.pump(2.0, lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & armed)
    up = c.pump(2.0, lambda m: m.get_type() == "SERVO_OUTPUT_RAW" and m.servo3_raw == 1800)
    assert up is not None, c.last.get("SERVO_OUTPUT_RAW")
    assert c.last["HEARTBEAT"].custom_mode == AUTO
    # A plain disarm in flight is refused (as ArduPlane and PX4 refuse it): the throttle stays.
    assert c.command_long(ML.MAV_CMD_COMPONENT_ARM_DISARM, 0) == ML.MAV_RESULT_FAILED
    c.wait_text("Disarm refused: in flight (force: param2 21196)", 1.0)
    for _ in range(10):
        assert c.servo(3) == 1800
    assert c.last["HEARTBEAT"].base_mode & armed
    # Disarmed (forced) in Auto: back to the minimum, the command stream still running.
    assert c.command_long(ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == ML.MAV_RESULT_ACCEPTED
    down = c.pump(1.0, lambda m: m.get_type() == "SERVO_OUTPUT_RAW" and m.servo3_raw == 1000)
    assert down is not None, c.last.get("SERVO_OUTPUT_RAW")
    for _ in range(5):
        assert c.servo(3) == 1000
    assert c.last["HEARTBEAT"].custom_mode == AUTO


def test_a_failed_pre_arm_check_refuses_to_arm_until_it_passes_or_is_forced(scenario_gateway):
    """The safety pilot's receiver loses its signal: SYS_STATUS's pre-arm bit (QGroundControl's
    "Ready To Fly") clears, an arm is refused naming the check, ArduPilot's force code (param2
    2989, MAVProxy's `arm throttle force`) arms anyway; with the signal back a plain arm works."""
    g = scenario_gateway(
        '[[event]]\nat_s = 3.0\nrc_signal = "lost"\n[[event]]\nat_s = 9.0\nrc_signal = "ok"\n'
    )
    c = client(g)
    prearm = ML.MAV_SYS_STATUS_PREARM_CHECK
    armed = ML.MAV_MODE_FLAG_SAFETY_ARMED
    ready = c.pump(5.0, lambda m: m.get_type() == "SYS_STATUS" and m.onboard_control_sensors_health & prearm)
    assert ready is not None and ready.onboard_control_sensors_present & prearm, c.last.get("SYS_STATUS")
    c.wait_text("RC signal Lost", 5.0)
    not_ready = c.pump(2.0, lambda m: m.get_type() == "SYS_STATUS" and not m.onboard_control_sensors_health & prearm)
    assert not_ready is not None
    assert not not_ready.onboard_control_sensors_health & ML.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    # Told unasked (QGroundControl lists it under "Not Ready"), then again as the refusal.
    why = "PreArm: no RC receiver signal"
    c.wait_text(why, 2.0)
    # (The announcement repeats only after 30 s: a text after the command is its answer.)
    t_asked = time.time()
    assert c.command_long(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ML.MAV_RESULT_FAILED
    c.pump(0.5)
    assert any(t >= t_asked and text == why for t, text in c.texts), c.texts
    c.pump(1.0)
    assert not c.last["HEARTBEAT"].base_mode & armed
    assert c.command_long(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1, 2989) == ML.MAV_RESULT_ACCEPTED
    c.wait_text("Armed (pre-arm checks forced)", 1.0)
    assert c.pump(2.0, lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & armed)
    assert c.command_long(ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == ML.MAV_RESULT_ACCEPTED
    assert c.pump(2.0, lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & armed)
    # The signal back: ready again, and a plain arm is obeyed.
    c.wait_text("RC signal Ok", 8.0)
    assert c.pump(2.0, lambda m: m.get_type() == "SYS_STATUS" and m.onboard_control_sensors_health & prearm)
    assert c.command_long(ML.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ML.MAV_RESULT_ACCEPTED
    assert c.pump(2.0, lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & armed)


def test_actuator_timeout_falls_back_to_manual(scenario_gateway):
    g = scenario_gateway('rc_switch = "auto"\n')
    c = client(g)
    engage_auto(c)
    c.pump(0.5)
    c.command = None
    t_stop = time.time()
    t_fell = c.wait_text("MANUAL: actuator commands timed out", 3.0)
    assert 0.35 <= t_fell - t_stop <= 1.0, f"{t_fell - t_stop:.2f} s"
    assert c.wait_mode(MANUAL) is not None


# --- timing ------------------------------------------------------------------------------------


def test_timepulse_lost_and_back_switches_both_ways_and_reports_each_step(scenario_gateway):
    events = ""
    for k in range(3):
        events += f'[[event]]\nat_s = {3.0 + 4 * k}\ntimepulse = "lost"\n'
        events += f'[[event]]\nat_s = {5.0 + 4 * k}\ntimepulse = "ok"\n'
    g = scenario_gateway(events)
    c = client(g)
    steps = {"TIMER": [], "TIMEPULSE2": []}
    deadline = time.time() + 25
    while time.time() < deadline and min(len(v) for v in steps.values()) < 3:
        msg = c.pump(1.0, lambda m: m.get_type() == "STATUSTEXT" and "Timing step to" in m.text)
        if msg is None:
            continue
        # "Timing step to TIMER: +101 us"
        words = msg.text.split()
        steps[words[3].rstrip(":")].append(float(words[4]))
    assert c.text_time("head timing: Timer") and c.text_time("head timing: TimePulse")
    assert min(len(v) for v in steps.values()) >= 2, steps
    # The head's steps are +100 us (the TIMEOUT cycle) and -100 us (the pulse's return), but
    # here they are measured on frames timed by this host's scheduler: a loaded machine moves
    # each figure by tens of us, and has been seen to hide it. The exact figures are checked
    # without a clock (head_pipeline.rs, the_vehicle_reports_the_time_source_steps_the_head_made);
    # here each must be a switch's step, never a period or a missed cycle's 20 ms.
    assert all(abs(x) <= 1000 for v in steps.values() for x in v), steps
    # The statistics message: switches counted, mean period 20 ms, jitter and missed cycles.
    d = c.pump(3.0, lambda m: m.get_type() == "DEBUG_FLOAT_ARRAY" and m.name == "CYCLE")
    assert d is not None
    data = list(d.data)
    assert data[6] >= 4  # switches
    assert abs(data[1] - 20000) < 200, data[:14]  # mean period, us
    assert data[2] > 0 and data[3] > 0  # std dev, max jitter
    assert data[4] >= 0
    s = c.pump(3.0, lambda m: m.get_type() == "SYS_STATUS")
    assert s.errors_count2 >= 4  # time-source switches


# --- scenario keys through sensorhead-sim --------------------------------------------------------

ALL_KEYS = """
rc_switch = "manual"
rc_switch_channel = 4
[[event]]
at_s = 2.0
rc_switch = "auto"
[[event]]
at_s = 3.0
rc_switch_us = 1700
[[event]]
at_s = 4.0
rc_signal = "lost"
[[event]]
at_s = 5.0
rc_signal = "ok"
[[event]]
at_s = 6.0
timepulse = "lost"
[[event]]
at_s = 7.0
timepulse = "ok"
[[event]]
at_s = 8.0
gps = "lost"
[[event]]
at_s = 9.5
gps = "ok"
[[event]]
at_s = 11.0
dsp = "stalled"
[[event]]
at_s = 12.0
dsp = "ok"
[[event]]
at_s = 13.0
link = "down"
[[event]]
at_s = 14.5
link = "up"
"""


def check_all_keys(c):
    """What the gateway shows for each key of ALL_KEYS, in order."""
    c.wait_text("RC switch to Auto", 10.0)
    s = c.pump(3.0, lambda m: m.get_type() == "SYS_STATUS" and not m.errors_count1 & 0b10)
    assert s is not None, "RC switch gate never opened"
    c.wait_text("RC switch pulse 1700 us", 3.0)
    r = c.pump(2.0, lambda m: m.get_type() == "RC_CHANNELS" and m.chan4_raw == 1700)
    assert r is not None, c.last.get("RC_CHANNELS")
    c.wait_text("RC signal Lost", 5.0)
    r = c.pump(2.0, lambda m: m.get_type() == "RC_CHANNELS" and m.rssi == 0)
    assert r is not None, c.last.get("RC_CHANNELS")
    c.wait_text("RC signal Ok", 3.0)
    c.wait_text("TIMEPULSE2 Lost", 3.0)
    c.wait_text("head timing: Timer", 2.0)
    c.wait_text("head timing: TimePulse", 3.0)
    c.wait_text("GPS Lost", 3.0)
    gps = c.pump(3.0, lambda m: m.get_type() == "GPS_RAW_INT" and m.fix_type < 3)
    assert gps is not None, c.last.get("GPS_RAW_INT")
    c.wait_text("GPS Ok", 3.0)
    c.wait_text("DSP Stalled", 4.0)
    s = c.pump(2.0, lambda m: m.get_type() == "SYS_STATUS" and m.errors_count1 & 0b1)
    assert s is not None, "head heartbeat gate never closed"
    c.wait_text("DSP Ok", 3.0)
    c.wait_text("Head link lost", 4.0)
    # Longer than STATUSTEXT's 50 bytes: MAVLink 2 chunks that join up.
    c.pump(0.5)
    joined = ["".join(parts[k] for k in sorted(parts)) for parts in c.chunks.values()]
    assert "Head link lost: no frames from the sensor head for 500 ms" in joined, c.chunks
    c.wait_text("Head link up", 4.0)


def test_scenario_keys_in_gateway(scenario_gateway):
    g = scenario_gateway(ALL_KEYS)
    check_all_keys(client(g))


def test_scenario_keys_in_sensorhead_sim(binaries, tmp_path):
    head_port = free_port()
    g = Gateway(
        binaries["gateway"],
        tmp_path,
        head_toml=f'[head]\nlink = "udp-listen:127.0.0.1:{head_port}"\n',
    ).start()
    scenario = tmp_path / "all-keys.toml"
    scenario.write_text(BASE_SCENARIO + ALL_KEYS)
    sim_log = open(tmp_path / "sim.log", "w")
    sim = subprocess.Popen(
        [
            str(binaries["sensorhead-sim"]),
            "--endpoint",
            f"udp:127.0.0.1:{head_port}",
            "--scenario",
            str(scenario),
        ],
        stdout=sim_log,
        stderr=subprocess.STDOUT,
    )
    try:
        c = client(g)
        # SYS_STATUS at 10 Hz, so that the 1 s between dsp = "ok" and link = "down" shows.
        c.m.mav.command_long_send(1, 1, ML.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                  ML.MAVLINK_MSG_ID_SYS_STATUS, 100_000, 0, 0, 0, 0, 0)
        # The sim's notes stay in its own log; the gateway shows their effects.
        seen = set()
        gates = []  # errors_count1 bits 0 (head heartbeat) and 1 (RC switch), per SYS_STATUS

        def effect(m):
            t = m.get_type()
            if t == "SYS_STATUS":
                gates.append((m.errors_count1 & 0b1, m.errors_count1 >> 1 & 0b1))
            if t == "RC_CHANNELS" and m.rssi == 0:
                seen.add("rc lost")
            if t == "GPS_RAW_INT" and m.fix_type < 3:
                seen.add("gps lost")
            return False

        c.pump(16.5, effect)
        texts = [t for _, t in c.texts]
        assert seen == {"rc lost", "gps lost"}, seen

        def closings(bit):
            states = [g[bit] for g in gates]
            return sum(1 for a, b in zip(states, states[1:]) if (a, b) == (0, 1))

        def openings(bit):
            states = [g[bit] for g in gates]
            return sum(1 for a, b in zip(states, states[1:]) if (a, b) == (1, 0))

        # Gate (a) closes twice after the first frames (dsp = "stalled", then link = "down")
        # and opens after each; gate (b) opens when rc_switch = "auto" (and after the lost RC
        # signal, which reads as Manual).
        assert closings(0) >= 2 and openings(0) >= 2, gates
        assert openings(1) >= 1, gates
        for words in ["head timing: Timer", "head timing: TimePulse", "Head link lost", "Head link up"]:
            assert any(words in t for t in texts), (words, texts)
        log = (tmp_path / "sim.log").read_text()
        for note in ["RC switch to Auto", "RC signal Lost", "TIMEPULSE2 Lost", "GPS Lost", "DSP Stalled", "head link Down", "head link Up"]:
            assert note in log, f"{note!r} not in the sim's log:\n{log}"
    finally:
        sim.send_signal(2)
        try:
            sim.wait(timeout=5)
        except subprocess.TimeoutExpired:
            sim.kill()
        sim_log.close()
        g.stop()


# --- mode numbering ----------------------------------------------------------------------------


def test_px4_numbering_and_the_standard_modes(scenario_gateway):
    """`[vehicle] mode_numbering = "px4"`: MAVSDK's requests and reports, QGroundControl's
    AVAILABLE_MODES sequence (REQUEST_MESSAGE param2 = 0, then mode_index 1..number_modes)."""
    px4_manual, px4_auto_mission = 1 << 16, (4 << 16) | (4 << 24)
    g = scenario_gateway('rc_switch = "auto"\n', extra_toml='[vehicle]\nmode_numbering = "px4"\n')
    c = client(g)
    c.wait_healthy()
    assert c.wait_mode(px4_manual) is not None
    # QGroundControl's request: ACK, then every mode.
    c.m.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, 435, 0, 0, 0, 0, 0, 0)
    modes = []
    while True:
        m = c.pump(2.0, lambda m: m.get_type() == "AVAILABLE_MODES")
        assert m is not None, modes
        modes.append((m.mode_index, m.number_modes, m.custom_mode, m.mode_name, m.standard_mode))
        if m.mode_index >= m.number_modes:
            break
    assert modes == [
        (1, 2, px4_manual, "MANUAL", ML.MAV_STANDARD_MODE_NON_STANDARD),
        (2, 2, px4_auto_mission, "AUTO", ML.MAV_STANDARD_MODE_MISSION),
    ]
    # MAVSDK's start_mission: DO_SET_MODE(p1 = 129, p2 = AUTO 4, p3 = MISSION 4).
    c.command = control_target(c.m, 0.0)
    c.pump(0.3)
    assert c.command_long(ML.MAV_CMD_DO_SET_MODE, 129, 4, 4) == ML.MAV_RESULT_ACCEPTED
    assert c.wait_mode(px4_auto_mission) is not None
    # CURRENT_MODE went out with the change (just before that HEARTBEAT), and on request.
    cm = c.last.get("CURRENT_MODE")
    assert cm is not None and cm.custom_mode == px4_auto_mission, cm
    c.m.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, 436, 0, 0, 0, 0, 0, 0)
    cm = c.pump(2.0, lambda m: m.get_type() == "CURRENT_MODE")
    assert cm is not None and cm.custom_mode == px4_auto_mission
    assert cm.intended_custom_mode == px4_auto_mission
    assert cm.standard_mode == ML.MAV_STANDARD_MODE_MISSION
    # MAVSDK's hold (AUTO.LOITER) is not this vehicle's Auto; Manual (PX4 main 1) always is.
    assert c.command_long(ML.MAV_CMD_DO_SET_MODE, 129, 4, 3) == ML.MAV_RESULT_DENIED
    assert c.command_long(ML.MAV_CMD_DO_SET_MODE, 129, 1, 0) == ML.MAV_RESULT_ACCEPTED
    assert c.wait_mode(px4_manual) is not None
    # DO_SET_STANDARD_MODE MISSION: Auto again; ArduPlane numbers are still understood.
    assert c.command_long(ML.MAV_CMD_DO_SET_STANDARD_MODE, ML.MAV_STANDARD_MODE_MISSION) == ML.MAV_RESULT_ACCEPTED
    assert c.wait_mode(px4_auto_mission) is not None
    assert c.set_mode(MANUAL) == ML.MAV_RESULT_ACCEPTED
    assert c.wait_mode(px4_manual) is not None


def test_bad_scenarios_and_sim_options_are_refused_by_name(binaries, tmp_path):
    """Out-of-range scenario values and sensorhead-sim options: a clear error naming the key,
    exit status 2 (gateway: not 0), never a panic or a silent fallback."""
    cases = [
        ("utc_start_unix_s = 18446744073709552\n", "utc_start_unix_s"),
        ("[[event]]\nat_s = 1.0\ncorrupt_bytes = 4000000000\n", "corrupt_bytes"),
        ("[wind]\nned_m_s = [nan, 0.0, 0.0]\n", "wind.ned_m_s"),
        ("[vibration]\naccel_rms_m_s2 = inf\n", "vibration"),
        ("[battery]\nact_voltage_v = nan\n", "battery.act_voltage_v"),
        ("[sensors]\ndiff_pressure_offset_pa = 5000.0\n", "sensors.diff_pressure_offset_pa"),
    ]
    for i, (text, key) in enumerate(cases):
        path = tmp_path / f"bad-{i}.toml"
        path.write_text(text)
        for cmd in (
            [str(binaries["sensorhead-sim"]), "--endpoint", "udp:127.0.0.1:9", "--scenario", str(path)],
            [str(binaries["gateway"]), "--scenario", str(path)],
        ):
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
            assert r.returncode != 0 and key in r.stderr, (cmd, r.returncode, r.stderr)
            assert "panicked" not in r.stderr, r.stderr
    for args, expect in [
        (["--flight", "bogus"], "bogus"),
        (["--speed", "1e-20"], "--speed"),
        (["--speed", "nan"], "--speed"),
    ]:
        r = subprocess.run(
            [str(binaries["sensorhead-sim"]), "--endpoint", "udp:127.0.0.1:9", *args],
            capture_output=True, text=True, timeout=30,
        )
        assert r.returncode == 2 and expect in r.stderr, (args, r.returncode, r.stderr)
