"""MAVProxy (PyPI, headless) through the gateway (issue 6 §3), over UDP and over the serial
radio path: parameter download without the ~11 s MAVLink-FTP wait, `mode MANUAL` accepted,
`mode AUTO` refused with the gateway's STATUSTEXT, and the telemetry in MAVProxy's own tlog.

MAVProxy runs in its ordinary interactive mode with commands written to its stdin (with
`--non-interactive` it never reads stdin, and `--cmd` runs before the link is up), with its
state, logs and HOME in the test's temporary directory and no GUI modules."""

import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from conftest import Gateway, free_port, pty_pair

ML = mavutil.mavlink
MAVPROXY = Path(sys.executable).parent / "mavproxy.py"


class MavProxy:
    """One MAVProxy process; its output lines are collected with arrival times."""

    def __init__(self, master, workdir, baud=None):
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.tlog = self.workdir / "mav.tlog"
        args = [sys.executable, str(MAVPROXY), f"--master={master}", "--source-system=255",
                f"--state-basedir={self.workdir}", f"--logfile={self.tlog}", "--show-errors"]
        if baud:
            args.append(f"--baudrate={baud}")
        env = dict(os.environ, HOME=str(self.workdir), PYTHONUNBUFFERED="1")
        env.pop("DISPLAY", None)
        self.proc = subprocess.Popen(
            args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, env=env, cwd=self.workdir,
        )
        self.lines = queue.Queue()
        self.all = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            item = (time.time(), line.rstrip("\n"))
            self.all.append(item)
            self.lines.put(item)

    def wait_for(self, text, timeout):
        """The time the first line containing `text` (after those already read) arrived."""
        deadline = time.time() + timeout
        while time.time() < deadline:
            try:
                t, line = self.lines.get(timeout=0.1)
            except queue.Empty:
                assert self.proc.poll() is None, "MAVProxy exited:\n" + self.output()
                continue
            if text in line:
                return t
        raise AssertionError(f"no {text!r} within {timeout} s:\n" + self.output())

    def wait_for_all(self, texts, timeout):
        """Waits until every one of `texts` is in a line read from now on, in any order."""
        deadline = time.time() + timeout
        left = list(texts)
        while left:
            try:
                _, line = self.lines.get(timeout=0.1)
            except queue.Empty:
                assert self.proc.poll() is None, "MAVProxy exited:\n" + self.output()
                assert time.time() < deadline, f"no {left!r} within {timeout} s:\n" + self.output()
                continue
            left = [t for t in left if t not in line]

    def command(self, line):
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def output(self):
        return "\n".join(l for _, l in self.all)

    def stop(self):
        if self.proc.poll() is None:
            try:
                # End of input stops MAVProxy's input loop, and MAVProxy with it ("exit" is
                # only a command with `set requireexit`).
                self.proc.stdin.close()
                self.proc.wait(timeout=10)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
        return self.output()


def read_tlog(path):
    """Every message in a tlog, with pymavlink (development dialect)."""
    mlog = mavutil.mavlink_connection(str(path), dialect="development")
    out = []
    while True:
        m = mlog.recv_match()
        if m is None:
            return out
        out.append(m)


def session(mp, g):
    """The MAVProxy session every transport must pass; returns the tlog's messages."""
    t_vehicle = mp.wait_for("Detected vehicle 1:1", timeout=60)
    t_params = mp.wait_for("Received", timeout=30)
    params_line = [l for _, l in mp.all if l.startswith("Received") and "parameters" in l]
    assert params_line and "(ftp)" not in params_line[0], mp.output()
    # The FTP attempt is NAKed at once, so PARAM_REQUEST_LIST follows within about a
    # second (MAVProxy's parameter check runs once a second); MAVProxy's FTP timeouts
    # would take ~11 s.
    print(f"parameters {t_params - t_vehicle:.2f} s after the vehicle was detected")
    assert t_params - t_vehicle < 5.0, (t_params - t_vehicle, mp.output())
    count = int(params_line[0].split()[1])
    assert count > 10

    mp.command("mode MANUAL")
    mp.wait_for("DO_SET_MODE: ACCEPTED", timeout=10)
    mp.command("mode AUTO")
    mp.wait_for("DO_SET_MODE: DENIED", timeout=10)
    # Pre-arm checks on request (MAV_CMD_RUN_PREARM_CHECKS); arming; in flight MAVProxy's
    # `disarm` is refused (the reason shown), `disarm force` obeyed.
    mp.command("arm prearms")
    mp.wait_for_all(["RUN_PREARM_CHECKS: ACCEPTED", "Pre-arm checks pass"], timeout=10)
    # `arm uncheck` / `arm check` edit ARMING_CHECK as for ArduPilot (its bit numbering).
    for command, value in (("arm uncheck airspeed", 33553918), ("arm check all", 1)):
        seen = len(mp.all)  # only what MAVProxy prints from now on counts
        mp.command(command)
        deadline = time.time() + 10
        while True:  # until MAVProxy's copy (from the vehicle's PARAM_VALUE) shows it
            mp.command("param show ARMING_CHECK")
            time.sleep(0.3)
            lines = [
                l for _, l in mp.all[seen:]
                if l.split()[-2:-1] == ["ARMING_CHECK"] and float(l.split()[-1]) == value
            ]
            if lines:
                break
            assert time.time() < deadline, (command, mp.output())
    mp.command("arm throttle")
    mp.wait_for_all(["COMPONENT_ARM_DISARM: ACCEPTED", "ARMED"], timeout=10)
    mp.command("disarm")
    mp.wait_for_all(
        ["COMPONENT_ARM_DISARM: FAILED", "Disarm refused: in flight (force: param2 21196)"], timeout=10
    )
    mp.command("disarm force")
    mp.wait_for_all(["Disarmed in flight (forced)", "DISARMED"], timeout=10)
    time.sleep(3.0)  # telemetry keeps flowing into the tlog (at 4 Hz if MAVProxy asked for its stream rate)
    mp.stop()
    return read_tlog(mp.tlog), count


def check_tlog(msgs, count):
    by_type = {}
    for m in msgs:
        by_type.setdefault(m.get_type(), []).append(m)
    for t in ("HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "SYS_STATUS",
              "VFR_HUD", "PARAM_VALUE", "COMMAND_ACK", "STATUSTEXT", "FILE_TRANSFER_PROTOCOL"):
        assert t in by_type, f"{t} missing from MAVProxy's tlog: {sorted(by_type)}"
    vehicle_hb = [h for h in by_type["HEARTBEAT"] if h.get_srcSystem() == 1]
    assert vehicle_hb and all(h.type == ML.MAV_TYPE_FIXED_WING for h in vehicle_hb)
    assert vehicle_hb[-1].custom_mode == 0  # still MANUAL
    acks = [(a.command, a.result) for a in by_type["COMMAND_ACK"] if a.command == ML.MAV_CMD_DO_SET_MODE]
    assert (ML.MAV_CMD_DO_SET_MODE, ML.MAV_RESULT_ACCEPTED) in acks
    assert (ML.MAV_CMD_DO_SET_MODE, ML.MAV_RESULT_DENIED) in acks
    texts = [s.text for s in by_type["STATUSTEXT"] if s.get_srcSystem() == 1]
    assert any(t.startswith("AUTO denied: ") for t in texts), texts  # the refusal, with its gate
    # ARMING_CHECK: every check (1), then all but airspeed (bit 9 of MAVProxy's full 25-bit
    # mask), then all again.
    arming = [p.param_value for p in by_type["PARAM_VALUE"] if p.param_id == "ARMING_CHECK"]
    assert arming[0] == 1 and (0b1111111111111111111111110 & ~(1 << 9)) in arming, arming
    assert arming[-1] == 1, arming
    # Every parameter index arrived.
    indices = {p.param_index for p in by_type["PARAM_VALUE"]}
    assert indices >= set(range(count))
    # The vehicle's FTP answers are NAKs (opcode 129) or session ACKs, never silence.
    ftp = [f for f in by_type["FILE_TRANSFER_PROTOCOL"] if f.get_srcSystem() == 1]
    assert ftp and all(f.payload[3] in (128, 129) for f in ftp)
    # Attitude is alive: samples that change (how many reach a Python process on a loaded
    # machine varies; the rates themselves are tested in test_gateway.py).
    att = by_type["ATTITUDE"]
    assert len(att) >= 10 and len({round(a.roll, 4) for a in att}) >= 5, len(att)


def test_mavproxy_over_udp(binaries, tmp_path):
    port = free_port()
    g = Gateway(
        binaries["gateway"], tmp_path,
        endpoints=f'[[mavlink.endpoints]]\nkind = "udp-client"\naddress = "127.0.0.1:{port}"\n',
    ).start()
    mp = MavProxy(f"udpin:127.0.0.1:{port}", tmp_path / "mavproxy-udp")
    try:
        msgs, count = session(mp, g)
    finally:
        mp.stop()
        g.stop()
    check_tlog(msgs, count)
    # The gateway's replay reads MAVProxy's tlog (same format) record for record.
    r = subprocess.run(
        [str(binaries["gateway"]), "replay", str(mp.tlog), "--to", f"udp:127.0.0.1:{free_port()}",
         "--speed", "0"],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert f"replayed {len(msgs)} packets" in r.stdout, (r.stdout, len(msgs))


@pytest.mark.skipif(shutil.which("socat") is None, reason="socat not installed")
def test_mavproxy_over_the_serial_radio(binaries, tmp_path):

    socat, gw_dev, gcs_dev = pty_pair(tmp_path, "radio")
    try:
        g = Gateway(
            binaries["gateway"], tmp_path,
            endpoints=f'[[mavlink.endpoints]]\nkind = "serial"\npath = "{gw_dev}"\nbaud = 57600\n',
        ).start()
        mp = MavProxy(str(gcs_dev), tmp_path / "mavproxy-serial", baud=57600)
        try:
            msgs, count = session(mp, g)
        finally:
            mp.stop()
            g.stop()
        check_tlog(msgs, count)
    finally:
        socat.terminate()
        socat.wait(timeout=5)


def test_mavproxy_joins_a_text_longer_than_one_statustext(binaries, tmp_path):
    """The head link lost for 1.5 s: "Head link lost: no frames from the sensor head for
    500 ms" is 56 bytes, sent in two MAVLink 2 chunks; MAVProxy prints it whole."""
    from test_selector import ScenarioGateway

    port = free_port()
    g = ScenarioGateway(
        binaries["gateway"], tmp_path,
        'flight = "circuit"\n[[event]]\nat_s = 4.0\nlink = "down"\n[[event]]\nat_s = 5.5\nlink = "up"\n',
        endpoints=f'[[mavlink.endpoints]]\nkind = "udp-client"\naddress = "127.0.0.1:{port}"\n',
    ).start()
    mp = MavProxy(f"udpin:127.0.0.1:{port}", tmp_path / "mavproxy-chunks")
    try:
        mp.wait_for("Head link lost: no frames from the sensor head for 500 ms", timeout=30)
        mp.wait_for("Head link up", timeout=10)
    finally:
        mp.stop()
        g.stop()


def stored_mission(path):
    """The mission items of the gateway's mission file: (frame, command, z) per line."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        f = line.split("#")[0].split()
        if f and f[0] == "mission":
            out.append((int(f[1]), int(f[2]), float(f[11])))
    return out


def test_mavproxy_edits_mission_items_with_a_partial_write(binaries, tmp_path):
    """`wp load` uploads a whole mission; `wp changealt` rewrites only the items it names
    with MISSION_WRITE_PARTIAL_LIST (for the last item MAVProxy asks for one past it, which
    the gateway reads as the last); the gateway's mission file shows each edit."""
    port = free_port()
    missions = tmp_path / "missions.txt"
    g = Gateway(
        binaries["gateway"], tmp_path,
        extra_toml=f'[vehicle]\nmissions_path = "{missions}"\n',
        endpoints=f'[[mavlink.endpoints]]\nkind = "udp-client"\naddress = "127.0.0.1:{port}"\n',
    ).start()
    plan = tmp_path / "plan.waypoints"
    rows = [(0, 1, 0, 38.7369, -9.1427, 50.0), (1, 0, 3, 38.7379, -9.1427, 100.0),
            (2, 0, 3, 38.7379, -9.1417, 110.0), (3, 0, 3, 38.7369, -9.1417, 120.0)]
    plan.write_text("QGC WPL 110\n" + "".join(
        f"{seq}\t{cur}\t{frame}\t16\t0\t0\t0\t0\t{lat}\t{lon}\t{alt}\t1\n"
        for seq, cur, frame, lat, lon, alt in rows))
    mp = MavProxy(f"udpin:127.0.0.1:{port}", tmp_path / "mavproxy-wp")

    def wait_stored(want, timeout=15):
        deadline = time.time() + timeout
        while stored_mission(missions) != want:
            assert time.time() < deadline, (stored_mission(missions), want, mp.output())
            time.sleep(0.1)

    try:
        mp.wait_for("Detected vehicle 1:1", timeout=60)
        mp.command(f"wp load {plan}")
        mp.wait_for("Sent all 4 waypoints", timeout=20)
        wait_stored([(0, 16, 50.0), (3, 16, 100.0), (3, 16, 110.0), (3, 16, 120.0)])
        mp.command("wp changealt 2 150")  # sends 2..3: items 2 and 3
        mp.wait_for("Sent all 4 waypoints", timeout=20)
        wait_stored([(0, 16, 50.0), (3, 16, 100.0), (3, 16, 150.0), (3, 16, 120.0)])
        mp.command("wp changealt 3 175")  # sends 3..4 on a four-item list
        mp.wait_for("Sent all 4 waypoints", timeout=20)
        wait_stored([(0, 16, 50.0), (3, 16, 100.0), (3, 16, 150.0), (3, 16, 175.0)])
        # MAVProxy's own download agrees.
        mp.command("wp list")
        mp.wait_for("Saved 4 waypoints", timeout=20)
    finally:
        out = mp.stop()
        log = g.stop()
    assert "rejected" not in out, out
    assert "panicked" not in log, log
