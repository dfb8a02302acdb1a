"""The radio-modem link (issue 6 §4): a serial endpoint on a pseudo-terminal pair, read by a
ground station that paces itself at 57600 baud (at most 5760 bytes per second), as a SiK radio
pair would deliver them.

While about twice the telemetry the radio can carry is offered, a mission upload and
a full parameter download complete over the radio; the gateway never writes faster than the
reader takes (the pty's backlog stays small, so nothing piles up in the radio's buffer); a UDP
client of the same gateway still gets its full 50 Hz; and the thinned and dropped frames are
counted per message type in the gateway's log.
"""

import fcntl
import os
import queue
import shutil
import struct
import termios
import threading
import time
from collections import Counter

import pytest
from pymavlink import mavutil

from conftest import Gateway, free_port, gcs_heartbeat, pty_pair, recv

mavutil.set_dialect("development")
ML = mavutil.mavlink

pytestmark = pytest.mark.skipif(shutil.which("socat") is None, reason="socat not installed")

BUDGET_BYTES_S = 5760  # 57600 baud, 10 bits per byte


class PacedRadio:
    """The ground side of the radio: reads at most `budget` bytes per second from the pty
    (10 ms steps, at most 100 ms of allowance saved up), parses MAVLink, and records the
    bytes read and how many bytes were waiting at each step."""

    def __init__(self, path, budget=BUDGET_BYTES_S):
        self.fd = os.open(str(path), os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self.mav = ML.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.budget = budget
        self.messages = queue.Queue()
        self.counts = Counter()
        self.vehicle_seq = None  # last sequence number from the vehicle (system 1)
        self.vehicle_frames = 0
        self.vehicle_gaps = 0  # frames missing between consecutive sequence numbers
        self.heartbeat_times = []  # when each of the vehicle's heartbeats was read
        self.bytes_read = 0
        self.backlog = []
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.t0 = time.time()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _waiting(self):
        buf = fcntl.ioctl(self.fd, termios.FIONREAD, b"\0\0\0\0")
        return struct.unpack("i", buf)[0]

    def _run(self):
        allowance = 0.0
        last = time.time()
        while not self.stop.is_set():
            time.sleep(0.01)
            now = time.time()
            allowance = min(allowance + (now - last) * self.budget, self.budget * 0.1)
            last = now
            waiting = self._waiting()
            self.backlog.append((now, waiting))
            n = min(int(allowance), waiting)
            if n <= 0:
                continue
            try:
                data = os.read(self.fd, n)
            except BlockingIOError:
                continue
            allowance -= len(data)
            with self.lock:
                self.bytes_read += len(data)
            msgs = self.mav.parse_buffer(data) or []
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    continue
                self.counts[m.get_type()] += 1
                if m.get_type() == "BATTERY_STATUS":
                    self.counts[f"BATTERY_STATUS{m.id}"] += 1
                if m.get_srcSystem() == 1 and m.get_srcComponent() == 1:
                    if m.get_type() == "HEARTBEAT":
                        self.heartbeat_times.append(now)
                    seq = m.get_seq()
                    if self.vehicle_seq is not None:
                        self.vehicle_gaps += (seq - self.vehicle_seq - 1) % 256
                    self.vehicle_seq = seq
                    self.vehicle_frames += 1
                self.messages.put(m)

    def send(self, msg):
        data = msg.pack(self.mav)
        while data:
            try:
                n = os.write(self.fd, data)
                data = data[n:]
            except BlockingIOError:
                time.sleep(0.001)

    def recv(self, types, timeout=5.0, cond=None):
        types = [types] if isinstance(types, str) else types
        deadline = time.time() + timeout
        while time.time() < deadline:
            try:
                m = self.messages.get(timeout=max(0.01, deadline - time.time()))
            except queue.Empty:
                return None
            if m.get_type() in types and (cond is None or cond(m)):
                return m
        return None

    def close(self):
        self.stop.set()
        self.thread.join(timeout=2)
        os.close(self.fd)


def upload_mission(radio, n):
    enc = radio.mav
    radio.send(enc.mission_count_encode(1, 1, n, ML.MAV_MISSION_TYPE_MISSION))
    sent = set()
    deadline = time.time() + 30
    while time.time() < deadline:
        m = radio.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout=5)
        assert m is not None, f"mission upload stalled after {len(sent)} items"
        if m.get_type() == "MISSION_ACK":
            return m, sent
        seq = m.seq
        sent.add(seq)
        radio.send(
            enc.mission_item_int_encode(
                1, 1, seq, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, ML.MAV_CMD_NAV_WAYPOINT,
                0, 1, 0, 0, 0, 0, int((38.7 + seq * 1e-3) * 1e7), int(-9.1 * 1e7), 100.0 + seq,
                ML.MAV_MISSION_TYPE_MISSION,
            )
        )
    raise AssertionError("mission upload did not finish")


def download_params(radio):
    """Like QGroundControl: the whole list, then the missing indices one by one."""
    radio.send(radio.mav.param_request_list_encode(1, 0))
    got, count, rerequests = {}, None, 0
    deadline = time.time() + 40
    while time.time() < deadline and (count is None or len(got) < count):
        p = radio.recv("PARAM_VALUE", timeout=3)
        if p is None:
            assert count is not None, "no PARAM_VALUE at all"
            for i in sorted(set(range(count)) - set(got)):
                radio.send(radio.mav.param_request_read_encode(1, 1, b"", i))
                rerequests += 1
            continue
        count = p.param_count
        got[p.param_index] = p
    return count, got, rerequests


def test_radio_link_keeps_to_its_budget_while_missions_and_params_flow(binaries, tmp_path):
    sock, gw_dev, gcs_dev = pty_pair(tmp_path, "radio")
    udp_port = free_port()
    # About 11 kB/s of telemetry offered: twice what the radio carries.
    heavy = (
        "[vehicle.streams]\nattitude_quaternion = 50.0\nscaled_imu = 50.0\nraw_imu = 50.0\n"
        "vfr_hud = 20.0\nrc_channels = 20.0\nservo_output_raw = 20.0\n"
    )
    g = Gateway(
        binaries["gateway"],
        tmp_path,
        extra_toml=heavy,
        endpoints=(
            f'[[mavlink.endpoints]]\nkind = "serial"\npath = "{gw_dev}"\nbaud = 57600\n\n'
            f'[[mavlink.endpoints]]\nkind = "udp-server"\nbind = "127.0.0.1:{udp_port}"\n'
        ),
    ).start()
    radio = None
    try:
        radio = PacedRadio(gcs_dev)
        radio.send(radio.mav.heartbeat_encode(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        assert radio.recv("HEARTBEAT", timeout=5, cond=lambda h: h.get_srcSystem() == 1)
        # Let the thinning settle on the full default telemetry.
        time.sleep(4)
        t_start = time.time()
        with radio.lock:
            bytes_start = radio.bytes_read
        counts_start = Counter(radio.counts)

        ack, items = upload_mission(radio, 20)
        assert ack.type == ML.MAV_MISSION_ACCEPTED
        assert items == set(range(20))
        count, got, rerequests = download_params(radio)
        assert count and count > 10
        assert sorted(got) == list(range(count)), "parameter download incomplete"
        # A command still gets its ACK promptly behind all that: within QGroundControl's 1.2 s
        # per try (MAVSDK's 0.5 s is a loopback figure; at 57600 baud it retries, as it would
        # with any vehicle on such a radio).
        radio.send(radio.mav.command_long_encode(1, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0))
        cmd_ack = radio.recv("COMMAND_ACK", timeout=1.2, cond=lambda a: a.command == 31337)
        assert cmd_ack is not None and cmd_ack.result == ML.MAV_RESULT_UNSUPPORTED
        time.sleep(3)

        elapsed = time.time() - t_start
        with radio.lock:
            rate = (radio.bytes_read - bytes_start) / elapsed
        during = radio.counts - counts_start
        # Telemetry kept flowing, thinned (from 50 Hz, to about 20 Hz under this load): attitude,
        # position, status, heartbeats.
        assert 12.0 <= during["ATTITUDE"] / elapsed <= 35.0, during
        assert during["GLOBAL_POSITION_INT"] > 0 and during["SYS_STATUS"] > 0, during
        # Both batteries get through, each in its own slot (neither replaces the other).
        assert during["BATTERY_STATUS0"] > 0 and during["BATTERY_STATUS1"] > 0, during
        # Heartbeats are never thinned or held back: at 1 Hz, no gap of 1.5 s, up to the end
        # (a count over the window would depend on the heartbeats' phase in it).
        t_end = time.time()
        beats = [t for t in radio.heartbeat_times if t >= t_start - 1.5] + [t_end]
        gaps = [b - a for a, b in zip(beats, beats[1:])]
        assert len(beats) >= 4 and max(gaps) <= 1.5, (gaps, during)
        # The budget is used (the reader, paced at the budget itself, cannot measure an
        # excess: that is the backlog's check below). The gateway never exceeded it: the reader
        # never fell behind, so the bytes waiting in the pty stayed a small fraction of a
        # second's worth.
        assert rate >= BUDGET_BYTES_S * 0.5, rate
        waiting = sorted(w for t, w in radio.backlog if t >= t_start)
        p95 = waiting[int(len(waiting) * 0.95)]
        # (A gateway writing faster than the reader takes fills the pty and socat's buffers,
        # several kB; within budget only the shaper's burst of 1/8 s waits.)
        assert p95 <= BUDGET_BYTES_S * 0.3, f"backlog p95 {p95} bytes: the gateway outpaces the radio"
        print(
            f"radio: {rate:.0f} B/s of {BUDGET_BYTES_S}, backlog p95 {p95} B, max {waiting[-1]} B, "
            f"ATTITUDE {during['ATTITUDE'] / elapsed:.1f} Hz, params re-requested {rerequests}"
        )

        # Thinning happens before the vehicle's frames are numbered: no false link loss.
        assert radio.vehicle_frames > 1000
        assert radio.vehicle_gaps <= radio.vehicle_frames * 0.005, (radio.vehicle_gaps, radio.vehicle_frames)

        # The UDP client is not held back by the radio: full 50 Hz ATTITUDE.
        m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{udp_port}", source_system=254, dialect="development")
        gcs_heartbeat(m)
        assert recv(m, "ATTITUDE", timeout=5) is not None
        t0, n = time.time(), 0
        while time.time() - t0 < 2.0:
            if m.recv_match(type="ATTITUDE", blocking=True, timeout=0.2) is not None:
                n += 1
        assert n / 2.0 >= 40.0, n
    finally:
        if radio is not None:
            radio.close()
        log = g.stop()
        sock.terminate()
        sock.wait(timeout=5)
    # Thinned frames are counted per message type.
    radio_lines = [line for line in log.splitlines() if "radio: tx" in line]
    assert radio_lines, log[-3000:]
    assert "thinned" in radio_lines[-1] and "ATTITUDE:" in radio_lines[-1], radio_lines[-1]


def test_radio_status_slows_telemetry_down(binaries, tmp_path):
    """A radio reporting a nearly full transmit buffer (RADIO_STATUS txbuf 10 %) gets less
    telemetry; when it reports room again (txbuf 100 %) the rates come back."""
    sock, gw_dev, gcs_dev = pty_pair(tmp_path, "radio")
    g = Gateway(
        binaries["gateway"],
        tmp_path,
        endpoints=f'[[mavlink.endpoints]]\nkind = "serial"\npath = "{gw_dev}"\nbaud = 57600\n',
    ).start()
    radio = None
    try:
        radio = PacedRadio(gcs_dev)

        def status(txbuf):
            # As a SiK radio injects it: system 51, component 68.
            mav = ML.MAVLink(None, srcSystem=51, srcComponent=68)
            radio.send(mav.radio_status_encode(200, 190, txbuf, 20, 18, 0, 0))

        def attitude_hz(seconds):
            c0 = radio.counts["ATTITUDE"]
            time.sleep(seconds)
            return (radio.counts["ATTITUDE"] - c0) / seconds

        assert radio.recv("HEARTBEAT", timeout=5) is not None
        time.sleep(3)
        before = attitude_hz(3)
        for _ in range(20):
            status(10)
            time.sleep(0.1)
        slowed = attitude_hz(3)
        for _ in range(60):
            status(100)
            time.sleep(0.05)
        recovered = attitude_hz(4)
        print(f"ATTITUDE over the radio: {before:.1f} Hz, txbuf 10 %: {slowed:.1f} Hz, txbuf 100 %: {recovered:.1f} Hz")
        assert slowed < before * 0.5, (before, slowed)
        assert recovered > slowed * 2, (slowed, recovered)
    finally:
        if radio is not None:
            radio.close()
        log = g.stop()
        sock.terminate()
        sock.wait(timeout=5)
    assert "RADIO_STATUS txbuf 100" in log, log[-2000:]
