"""QGroundControl's initial-connect sequence, replayed step by step against the gateway.

QGroundControl cannot run here, so this client does what its sources do when a vehicle's
first HEARTBEAT arrives (src/Vehicle/InitialConnectStateMachine.cc and the managers it
drives), with the same timeouts, and fails where QGroundControl would have had to retry or
give up:

1. REQUEST_MESSAGE(AUTOPILOT_VERSION) to component 1 (`Vehicle::requestMessage`: command
   ACK timeout 3000 ms, 3 tries; the message may arrive before or after the ACK). The
   capability bits decide what QGroundControl asks later (MISSION_FENCE and MISSION_RALLY
   gate the fence and rally downloads in `GeoFenceManager::supported` /
   `RallyPointManager::supported`).
2. MAV_CMD_REQUEST_PROTOCOL_VERSION (QGroundControl 4.x still sends it): any ACK at once.
3. REQUEST_MESSAGE(AVAILABLE_MODES, param2 = 0: all modes), `StandardModes::request`: the
   modes arrive one message each, complete when `mode_index >= number_modes` (1-based).
4. REQUEST_MESSAGE(COMPONENT_METADATA), then REQUEST_MESSAGE(COMPONENT_INFORMATION)
   (`RequestMetaDataTypeStateMachine`): UNSUPPORTED at once, so no download is attempted.
5. PARAM_REQUEST_LIST to component 0 (`ParameterManager::refreshAllParameters`): first
   PARAM_VALUE within 5000 ms (initial request timeout), no gap above 3000 ms (waiting-param
   timeout, after which QGroundControl asks for the missing indices one by one: here, a
   failure), every index 0..count-1 exactly as announced.
6. MISSION_REQUEST_LIST for mission, fence and rally (`PlanManager::loadFromVehicle`): each
   MISSION_COUNT within 1500 ms (PlanManager's ACK timeout), items with MISSION_REQUEST_INT,
   MISSION_ACK at the end.
7. SYSTEM_TIME (QGroundControl sends its clock to a vehicle) and PING (round trip).

Throughout, the client sends its GCS HEARTBEAT at 1 Hz, as QGroundControl does.
"""

import time

from pymavlink import mavutil

from conftest import recv

ML = mavutil.mavlink

# QGroundControl's timeouts (Vehicle.h, ParameterManager.cc, PlanManager.h), seconds.
COMMAND_ACK_TIMEOUT_S = 1.2  # per try (MavCommandQueue); QGC retries after it
PARAM_FIRST_TIMEOUT_S = 5.0
PARAM_GAP_TIMEOUT_S = 3.0
PLAN_ACK_TIMEOUT_S = 1.5

NEEDED_CAPABILITIES = (
    ML.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | ML.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | ML.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | ML.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | ML.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | ML.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)


class QgcClient:
    """A pymavlink connection that behaves like QGroundControl's Vehicle on connect."""

    def __init__(self, m):
        self.m = m
        self.next_heartbeat = 0.0
        self.steps = []  # (name, seconds)
        self.seen_texts = []

    def tick(self):
        now = time.time()
        if now >= self.next_heartbeat:
            self.m.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.next_heartbeat = now + 1.0

    def recv(self, types, timeout, cond=None):
        deadline = time.time() + timeout
        while True:
            self.tick()
            left = deadline - time.time()
            if left <= 0:
                return None
            msg = self.m.recv_match(blocking=True, timeout=min(left, 0.2))
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if msg.get_type() == "STATUSTEXT":
                self.seen_texts.append(msg.text)
            if msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
                continue
            if msg.get_type() in types and (cond is None or cond(msg)):
                return msg

    def step(self, name, fn):
        t0 = time.time()
        result = fn()
        self.steps.append((name, time.time() - t0))
        return result

    def command(self, command, *params):
        """COMMAND_LONG to (1, 1); the ACK must come within QGroundControl's first try."""
        p = list(params) + [0.0] * (7 - len(params))
        self.m.mav.command_long_send(1, 1, command, 0, *p)
        ack = self.recv(["COMMAND_ACK"], COMMAND_ACK_TIMEOUT_S, lambda a: a.command == command)
        assert ack is not None, f"command {command}: no COMMAND_ACK within {COMMAND_ACK_TIMEOUT_S} s (QGC retries)"
        return ack

    def request_message(self, msg_id, msg_type, *params):
        """QGroundControl's Vehicle::requestMessage: ACK and message, in either order."""
        p = [float(msg_id)] + list(params) + [0.0] * (6 - len(params))
        self.m.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, *p)
        ack = None
        got = None
        deadline = time.time() + COMMAND_ACK_TIMEOUT_S
        while time.time() < deadline and (ack is None or (ack.result == ML.MAV_RESULT_ACCEPTED and got is None)):
            msg = self.recv(
                ["COMMAND_ACK", msg_type],
                deadline - time.time(),
                lambda x: x.get_type() != "COMMAND_ACK" or x.command == ML.MAV_CMD_REQUEST_MESSAGE,
            )
            if msg is None:
                break
            if msg.get_type() == "COMMAND_ACK":
                ack = msg
            else:
                got = got or msg
        assert ack is not None, f"REQUEST_MESSAGE({msg_type}): no ACK within {COMMAND_ACK_TIMEOUT_S} s"
        return ack, got


def upload(m, mission_type, commands):
    """The mission protocol, planner side: one item per command, around a point."""
    m.mav.mission_count_send(1, 1, len(commands), mission_type)
    while True:
        msg = recv(m, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"])
        assert msg is not None, "the vehicle stopped asking for items"
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        cmd, p1 = commands[msg.seq]
        m.mav.mission_item_int_send(
            1, 1, msg.seq, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1, p1, 0, 0, 0,
            # (A zig-zag: the fence's three vertices make a triangle, not a line.)
            -198500000 + 10000 * msg.seq, -439500000 + 10000 * (msg.seq % 2), 100.0, mission_type,
        )


def test_qgroundcontrol_initial_connect_needs_no_retry(gateway):
    g = gateway()
    # The plan a planner stored before QGroundControl connects, so that the connect sequence
    # has items of every type to fetch.
    planner = g.udp_client(source_system=254)
    wp, vertex = ML.MAV_CMD_NAV_WAYPOINT, ML.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    stored = {
        ML.MAV_MISSION_TYPE_MISSION: [(wp, 0), (wp, 0), (wp, 0)],
        ML.MAV_MISSION_TYPE_FENCE: [(vertex, 3), (vertex, 3), (vertex, 3)],
        ML.MAV_MISSION_TYPE_RALLY: [(ML.MAV_CMD_NAV_RALLY_POINT, 0)],
    }
    for mission_type, commands in stored.items():
        assert upload(planner, mission_type, commands) == ML.MAV_MISSION_ACCEPTED, mission_type
    q = QgcClient(g.udp_client())

    hb = q.step("first HEARTBEAT", lambda: q.recv(["HEARTBEAT"], 3.0))
    assert hb is not None and hb.type == ML.MAV_TYPE_FIXED_WING
    q.m.mav.system_time_send(int(time.time() * 1e6), 0)

    # 1. AUTOPILOT_VERSION.
    ack, version = q.step(
        "AUTOPILOT_VERSION", lambda: q.request_message(ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
    )
    assert ack.result == ML.MAV_RESULT_ACCEPTED and version is not None
    assert version.capabilities & NEEDED_CAPABILITIES == NEEDED_CAPABILITIES, hex(version.capabilities)

    # 2. Protocol version (QGroundControl 4.x): answered at once, whatever the result.
    q.step("REQUEST_PROTOCOL_VERSION", lambda: q.command(ML.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1))

    # 3. Standard modes.
    def modes():
        ack, first = q.request_message(ML.MAVLINK_MSG_ID_AVAILABLE_MODES, "AVAILABLE_MODES", 0)
        assert ack.result == ML.MAV_RESULT_ACCEPTED, f"AVAILABLE_MODES: {ack.result}"
        got = [first] if first is not None else []
        while not got or got[-1].mode_index < got[-1].number_modes:
            nxt = q.recv(["AVAILABLE_MODES"], COMMAND_ACK_TIMEOUT_S)
            assert nxt is not None, f"AVAILABLE_MODES stopped after {len(got)}"
            got.append(nxt)
        return got

    available = q.step("AVAILABLE_MODES", modes)
    n = available[0].number_modes
    assert [a.mode_index for a in available] == list(range(1, n + 1))
    names = {a.mode_name for a in available}
    assert {"MANUAL", "AUTO"} <= names, names

    # 4. Component metadata: UNSUPPORTED at once, both generations.
    for msg_id, name in (
        (397, "COMPONENT_METADATA"),
        (395, "COMPONENT_INFORMATION"),
    ):
        ack, _ = q.step(name, lambda i=msg_id, t=name: q.request_message(i, t))
        assert ack.result == ML.MAV_RESULT_UNSUPPORTED, (name, ack.result)

    # 5. Parameters.
    def params():
        q.m.mav.param_request_list_send(1, 0)
        values = {}
        count = None
        timeout = PARAM_FIRST_TIMEOUT_S
        while count is None or len(values) < count:
            p = q.recv(["PARAM_VALUE"], timeout)
            assert p is not None, (
                f"PARAM_VALUE: {len(values)} of {count} then silence > {timeout} s (QGC would re-request)"
            )
            timeout = PARAM_GAP_TIMEOUT_S
            count = p.param_count if count is None else count
            assert p.param_count == count, "param_count changed during the download"
            assert 0 <= p.param_index < count, p.param_index
            assert p.param_type == ML.MAV_PARAM_TYPE_REAL32, (p.param_id, p.param_type)
            assert p.param_index not in values or values[p.param_index] == p.param_id
            values[p.param_index] = p.param_id
        assert len(set(values.values())) == count, "duplicate parameter names"
        return count

    n_params = q.step("parameters", params)
    print(f"{n_params} parameters; modes {sorted(names)}")
    assert n_params > 20

    # 6. Mission, fence, rally.
    def plan(mission_type):
        q.m.mav.mission_request_list_send(1, 1, mission_type)
        c = q.recv(["MISSION_COUNT"], PLAN_ACK_TIMEOUT_S, lambda c: c.mission_type == mission_type)
        assert c is not None, f"MISSION_COUNT type {mission_type}: none within {PLAN_ACK_TIMEOUT_S} s"
        for seq in range(c.count):
            q.m.mav.mission_request_int_send(1, 1, seq, mission_type)
            item = q.recv(
                ["MISSION_ITEM_INT"], PLAN_ACK_TIMEOUT_S, lambda i, s=seq: i.seq == s and i.mission_type == mission_type
            )
            assert item is not None, f"MISSION_ITEM_INT {seq} type {mission_type}: none"
        q.m.mav.mission_ack_send(1, 1, ML.MAV_MISSION_ACCEPTED, mission_type)
        return c.count

    for mission_type, name in (
        (ML.MAV_MISSION_TYPE_MISSION, "mission"),
        (ML.MAV_MISSION_TYPE_FENCE, "fence"),
        (ML.MAV_MISSION_TYPE_RALLY, "rally"),
    ):
        count = q.step(name, lambda t=mission_type: plan(t))
        assert count == len(stored[mission_type]), (name, count)

    # 7. PING round trip (the gateway answers to our system and component).
    def ping():
        q.m.mav.ping_send(int(time.time() * 1e6), 7, 0, 0)
        return q.recv(["PING"], 1.0, lambda p: p.seq == 7 and p.target_system == 255)

    assert q.step("PING", ping) is not None

    # The whole sequence, as QGroundControl's progress bar would take it.
    total = sum(s for _, s in q.steps)
    print("QGC connect sequence: " + ", ".join(f"{n} {s * 1000:.0f} ms" for n, s in q.steps))
    # A vehicle that answers everything at once connects in well under the sum of timeouts.
    assert total < 10.0, q.steps
    # Nothing in the sequence made the vehicle complain.
    assert not [t for t in q.seen_texts if "error" in t.lower()], q.seen_texts
