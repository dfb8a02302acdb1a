"""Telemetry logs (issue 6 §5): the gateway's tlog read back by pymavlink's mavlogdump.py,
size-based rotation, `gateway replay` into a pymavlink listener, and a log directory that
cannot be written (one error, the gateway carries on)."""

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from conftest import free_port, gcs_heartbeat, recv

ML = mavutil.mavlink
MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"
NAME = re.compile(r"^gateway-\d{8}T\d{6}Z-(\d{4})\.tlog$")


def tlogs(directory):
    """The gateway's tlog files in `directory`, oldest first."""
    files = [p for p in Path(directory).iterdir() if NAME.match(p.name)]
    return sorted(files, key=lambda p: p.name)


def mavlogdump(path):
    """mavlogdump.py's JSON output for `path`: a list of {meta, data}."""
    out = subprocess.run(
        [sys.executable, str(MAVLOGDUMP), "--dialect", "development", "--format", "json",
         "--show-source", str(path)],
        check=True, capture_output=True, text=True, timeout=120,
    ).stdout
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


def read_tlog(path):
    """Every message in a tlog, read with pymavlink."""
    mlog = mavutil.mavlink_connection(str(path), dialect="development")
    out = []
    while (msg := mlog.recv_match()) is not None:
        out.append(msg)
    return out


def error_lines(log):
    return [l for l in log.splitlines() if " ERROR " in l and "tlog" in l]


def exercise(g, seconds=3.0):
    """A client that announces itself, sends a command and listens for `seconds`."""
    m = g.udp_client()
    assert recv(m, "HEARTBEAT", timeout=5) is not None
    m.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0,
                            ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    assert recv(m, "COMMAND_ACK", cond=lambda a: a.command == ML.MAV_CMD_REQUEST_MESSAGE) is not None
    deadline = time.time() + seconds
    while time.time() < deadline:
        m.recv_match(blocking=True, timeout=0.2)
    gcs_heartbeat(m)
    time.sleep(0.2)
    return m


def test_session_tlog_reads_with_mavlogdump(gateway):
    t_start = time.time()
    g = gateway()
    exercise(g)
    log = g.stop()
    t_end = time.time()
    assert "tlog: recording" in log
    assert not error_lines(log), log
    files = tlogs(g.tlog_dir)
    assert len(files) == 1, files
    dump = mavlogdump(files[0])
    assert len(dump) > 100
    types = {d["meta"]["type"] for d in dump}
    assert "BAD_DATA" not in types
    # Both directions: the vehicle's telemetry and answers, and the client's messages.
    for t in ("HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS", "COMMAND_ACK",
              "AUTOPILOT_VERSION", "COMMAND_LONG"):
        assert t in types, f"{t} missing from {sorted(types)}"
    senders = {(d["meta"]["srcSystem"], d["meta"]["type"]) for d in dump}
    assert (1, "HEARTBEAT") in senders and (255, "HEARTBEAT") in senders
    assert (255, "COMMAND_LONG") in senders and (1, "COMMAND_ACK") in senders
    # Timestamps: wall-clock seconds of this session, never going back.
    stamps = [d["meta"]["timestamp"] for d in dump]
    assert all(b >= a for a, b in zip(stamps, stamps[1:]))
    assert t_start - 1.0 <= stamps[0] and stamps[-1] <= t_end + 1.0
    # Every record is exactly timestamp + packet: pymavlink's own reader finds no bad data
    # and the byte count matches.
    msgs = read_tlog(files[0])
    assert all(m.get_type() != "BAD_DATA" for m in msgs)
    assert len(msgs) == len(dump)
    assert sum(8 + len(m.get_msgbuf()) for m in msgs) == files[0].stat().st_size


def test_files_rotate_by_size_and_old_ones_are_deleted(gateway, tmp_path):
    directory = tmp_path / "rotating"
    g = gateway(extra_toml=f'[tlog]\ndirectory = "{directory}"\nmax_file_bytes = 4096\nfiles_kept = 3\n')
    exercise(g, seconds=3.0)
    log = g.stop()
    assert not error_lines(log), log
    files = tlogs(directory)
    assert len(files) == 3, files
    indices = [int(NAME.match(p.name).group(1)) for p in files]
    # About 150 packets/s of ~45 bytes for 4 s: several 4 KiB files were written, the
    # oldest deleted, the newest three kept.
    assert indices == list(range(indices[0], indices[0] + 3)) and indices[0] >= 2, indices
    for p in files:
        assert p.stat().st_size <= 4096
    for p in files[:-1]:
        assert p.stat().st_size > 4096 - 300, "rotated long before the limit"
        assert {d["meta"]["type"] for d in mavlogdump(p)} - {"BAD_DATA"}


def test_replay_into_a_pymavlink_listener(gateway, binaries):
    g = gateway()
    exercise(g, seconds=2.0)
    g.stop()
    path = tlogs(g.tlog_dir)[0]
    recorded = [m.get_msgbuf() for m in read_tlog(path) if m.get_srcSystem() == 1]
    assert len(recorded) > 100
    port = free_port()
    listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="development")
    proc = subprocess.Popen(
        [str(binaries["gateway"]), "replay", str(path), "--to", f"udp:127.0.0.1:{port}",
         "--speed", "4", "--source-system", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    got = []
    deadline = time.time() + 30
    while time.time() < deadline:
        msg = listener.recv_match(blocking=True, timeout=0.5)
        if msg is None:
            if proc.poll() is not None:
                break
            continue
        if msg.get_type() != "BAD_DATA":
            got.append(msg)
    out = proc.communicate(timeout=10)[0]
    assert proc.returncode == 0, out
    assert f"replayed {len(recorded)} packets" in out, out
    # Loopback UDP: everything arrives, byte for byte, in the recorded order, from the
    # vehicle only.
    assert len(got) == len(recorded), (len(got), len(recorded))
    assert [bytes(m.get_msgbuf()) for m in got] == [bytes(b) for b in recorded]
    assert {m.get_srcSystem() for m in got} == {1}


def test_replay_rejects_bad_input(binaries, tmp_path):
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(b"\x00" * 8 + b"this is not MAVLink")
    for args, expect in [
        ([str(bad), "--to", "udp:127.0.0.1:9"], "not a tlog: byte 8"),
        ([str(tmp_path / "none.tlog"), "--to", "udp:127.0.0.1:9"], "none.tlog"),
        ([str(bad), "--to", "tcp:127.0.0.1:9"], "expected udp:HOST:PORT"),
        ([str(bad), "--to", "udp:127.0.0.1:9", "--speed=-2"], "bad replay speed"),
    ]:
        r = subprocess.run([str(binaries["gateway"]), "replay", *args],
                           capture_output=True, text=True, timeout=30)
        assert r.returncode != 0
        assert expect in r.stderr, r.stderr
        assert "panicked" not in r.stderr


def test_unwritable_directory_one_error_and_the_gateway_carries_on(gateway, tmp_path):
    # Running as root, a read-only directory would still be writable; a path under a
    # regular file cannot be created by anyone (ENOTDIR).
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("x")
    g = gateway(extra_toml=f'[tlog]\ndirectory = "{blocker}/tlogs"\n')
    m = exercise(g, seconds=1.0)
    m.mav.command_long_send(1, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0,
                            ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    assert recv(m, "AUTOPILOT_VERSION") is not None
    log = g.stop()
    errors = error_lines(log)
    assert len(errors) == 1, log
    assert "cannot create tlog directory" in errors[0] and "Not a directory" in errors[0]
    assert "telemetry logging stopped" in errors[0]


def test_directory_lost_mid_session_one_error(gateway, tmp_path):
    directory = tmp_path / "lost"
    g = gateway(extra_toml=f'[tlog]\ndirectory = "{directory}"\nmax_file_bytes = 4096\n')
    m = g.udp_client()
    assert recv(m, "HEARTBEAT", timeout=5) is not None
    # The directory goes away (as a USB stick does) and a file takes its name: the next
    # file cannot be created.
    directory.rename(tmp_path / "moved")
    directory.write_text("x")
    time.sleep(2.0)  # several 4 KiB files' worth of traffic
    m.mav.command_long_send(1, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = recv(m, "COMMAND_ACK", cond=lambda a: a.command == 31337)
    assert ack is not None and ack.result == ML.MAV_RESULT_UNSUPPORTED
    assert recv(m, "ATTITUDE") is not None
    log = g.stop()
    errors = error_lines(log)
    assert len(errors) == 1, log
    assert "cannot create tlog" in errors[0], errors[0]
    # What was written before is intact.
    kept = tlogs(tmp_path / "moved")
    assert kept and mavlogdump(kept[0])
    assert os.path.getsize(kept[0]) <= 4096


def mount_tiny_tmpfs(path, size="16k"):
    """Mounts a tmpfs of `size` at `path`; False if this machine does not allow it."""
    path.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                       capture_output=True, text=True)
    return r.returncode == 0


def test_full_disk_one_error_and_the_gateway_carries_on(gateway, tmp_path):
    disk = tmp_path / "disk"
    if not mount_tiny_tmpfs(disk):
        pytest.skip("cannot mount a tmpfs here (needs root); the full-disk path is covered by "
                    "the Rust test on /dev/full")
    try:
        g = gateway(extra_toml=f'[tlog]\ndirectory = "{disk}"\n')
        m = g.udp_client()
        assert recv(m, "HEARTBEAT", timeout=5) is not None
        # ~7 KB/s of telemetry fills 16 KiB within a few seconds; keep talking past that.
        deadline = time.time() + 20
        while time.time() < deadline and not error_lines(g.read_log()):
            m.recv_match(blocking=True, timeout=0.2)
        time.sleep(1.0)
        m.mav.command_long_send(1, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = recv(m, "COMMAND_ACK", cond=lambda a: a.command == 31337)
        assert ack is not None and ack.result == ML.MAV_RESULT_UNSUPPORTED
        assert recv(m, "ATTITUDE") is not None
        log = g.stop()
        errors = error_lines(log)
        assert len(errors) == 1, log
        assert "No space left on device" in errors[0] and "telemetry logging stopped" in errors[0]
        # What fitted is readable up to the last whole record.
        kept = tlogs(disk)
        assert len(kept) == 1
        mlog = mavutil.mavlink_connection(str(kept[0]), dialect="development")
        good = 0
        while (msg := mlog.recv_match()) is not None:
            good += msg.get_type() != "BAD_DATA"
        assert good > 50
        # And it replays: every whole record sent, the cut-off end noted, exit 0.
        r = subprocess.run([str(g.binary), "replay", str(kept[0]), "--to",
                            f"udp:127.0.0.1:{free_port()}", "--speed", "0"],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        sent = int(r.stdout.split()[1])
        assert sent == good, (r.stdout, good)
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)
