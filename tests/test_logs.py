"""Log download of the gateway's tlogs: pymavlink by hand, MAVProxy's `log` module (over UDP
and over the 57600-baud serial radio) and MAVSDK's LogFiles plugin each list the logs and
download one byte for byte; no download while armed; the downloads are not recorded in the
tlog being written."""

import asyncio
import contextlib
import os
import random
import shutil
import time

import pytest
from pymavlink import mavutil

from conftest import Gateway, free_port, pty_pair, recv
from test_mavsdk import make_stack  # noqa: F401 (the fixture)

ML = mavutil.mavlink
# Two earlier sessions' tlogs (random bytes serve as well): one whose size is not a multiple
# of 90 bytes (the download ends with a short packet), and one that is (the client, with
# every byte, asks from the end and gets a packet of count 0). They are older than the file
# the gateway is writing.
OLD = [("gateway-20250101T000000Z-0000.tlog", 100_017), ("gateway-20250102T000000Z-0000.tlog", 9_000)]


def seed_logs(g):
    g.tlog_dir.mkdir(parents=True, exist_ok=True)
    rnd = random.Random(7)
    contents = []
    for i, (name, size) in enumerate(OLD):
        data = bytes(rnd.getrandbits(8) for _ in range(size))
        path = g.tlog_dir / name
        path.write_bytes(data)
        t = time.time() - 86_400 * (len(OLD) - i)
        os.utime(path, (t, t))
        contents.append(data)
    return contents


def entries_of(m, timeout=5.0):
    m.mav.log_request_list_send(1, 1, 0, 0xFFFF)
    entries = {}
    deadline = time.time() + timeout
    while time.time() < deadline:
        e = recv(m, "LOG_ENTRY", timeout=deadline - time.time())
        assert e is not None, f"only {len(entries)} entries"
        entries[e.id] = e
        if len(entries) == e.num_logs:
            return entries
    raise AssertionError(f"only {len(entries)} entries in {timeout} s")


def download(m, log_id, size, timeout=20.0):
    """The whole log, as MAVProxy asks for it: one request to the end, then (with every byte
    of a file that ends on a 90-byte boundary) one from the end, answered with count 0."""
    m.mav.log_request_data_send(1, 1, log_id, 0, 0xFFFFFFFF)
    data = bytearray()
    deadline = time.time() + timeout
    while True:
        d = recv(m, "LOG_DATA", timeout=deadline - time.time())
        assert d is not None, f"{len(data)} bytes, then nothing"
        assert d.id == log_id and d.ofs == len(data), (d.id, d.ofs, len(data))
        data += bytes(d.data[: d.count])
        if d.count < 90:
            return bytes(data)
        if len(data) == size:
            m.mav.log_request_data_send(1, 1, log_id, size, 0xFFFFFFFF)


def test_pymavlink_lists_and_downloads_and_nothing_while_armed(binaries, tmp_path):
    g = Gateway(binaries["gateway"], tmp_path)
    contents = seed_logs(g)
    g.start()
    try:
        m = g.udp_client()
        time.sleep(1.5)  # the tlog writer flushes every second: this session's file has bytes
        entries = entries_of(m)
        assert sorted(entries) == [0, 1, 2]
        assert all(e.num_logs == 3 and e.last_log_num == 2 for e in entries.values())
        assert [entries[i].size for i in (0, 1)] == [len(c) for c in contents]
        # The newest is this session's own tlog, dated now.
        assert entries[2].size > 0 and abs(entries[2].time_utc - time.time()) < 120
        assert entries[0].time_utc < entries[1].time_utc < entries[2].time_utc

        assert download(m, 0, entries[0].size) == contents[0]
        assert download(m, 1, entries[1].size) == contents[1]  # ends with the count-0 packet
        # This session's own file, as far as the listing saw it.
        current = sorted(g.tlog_dir.glob("*.tlog"))[-1]
        own = download(m, 2, entries[2].size)
        assert len(own) == entries[2].size
        assert current.read_bytes()[: entries[2].size] == own

        # A log that does not exist is told.
        m.mav.log_request_data_send(1, 1, 9, 0, 0xFFFFFFFF)
        t = recv(m, "STATUSTEXT", cond=lambda t: "Log 9" in t.text)
        assert t.text == "Log 9 does not exist: 3 logs"

        # Armed (the simulated aircraft flies): refused, and nothing comes.
        m.mav.command_long_send(1, 1, ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = recv(m, "COMMAND_ACK", cond=lambda a: a.command == ML.MAV_CMD_COMPONENT_ARM_DISARM)
        assert ack.result == ML.MAV_RESULT_ACCEPTED
        m.mav.log_request_data_send(1, 1, 0, 0, 0xFFFFFFFF)
        t = recv(m, "STATUSTEXT", cond=lambda t: "Log download" in t.text)
        assert t.text == "Log download refused: armed (disarm first)"
        assert recv(m, "LOG_DATA", timeout=1.0) is None
    finally:
        g.stop()
    # The downloads went out, but the tlog has only their requests.
    mlog = mavutil.mavlink_connection(str(current), dialect="development")
    types = set()
    while (msg := mlog.recv_match()) is not None:
        types.add(msg.get_type())
    assert "LOG_REQUEST_DATA" in types and "LOG_ENTRY" in types
    assert "LOG_DATA" not in types


def mavproxy_download(mp, contents, workdir, timeout):
    mp.wait_for("online system 1", timeout=20)
    mp.command("log list")
    mp.wait_for("Log 2  numLogs 3 lastLog 2", timeout=15)
    for log_id in (1, 0):
        out = workdir / f"got{log_id}.bin"
        mp.command(f"log download {log_id} {out}")
        mp.wait_for(f"Finished downloading {out}", timeout=timeout)
        assert out.read_bytes() == contents[log_id]


def test_mavproxy_log_list_and_download(binaries, tmp_path):
    from test_mavproxy import MavProxy

    port = free_port()
    g = Gateway(
        binaries["gateway"], tmp_path,
        endpoints=f'[[mavlink.endpoints]]\nkind = "udp-client"\naddress = "127.0.0.1:{port}"\n',
    )
    contents = seed_logs(g)
    g.start()
    mp = MavProxy(f"udpin:127.0.0.1:{port}", tmp_path / "mavproxy")
    try:
        mavproxy_download(mp, contents, tmp_path, timeout=30)
    finally:
        mp.stop()
        g.stop()


class RadioSession:
    """A gateway serving the seeded logs on a 57600-baud serial radio (a socat pty pair), and
    MAVProxy on the far end, online and with the log list read. `log` is the gateway's log
    once the session has ended."""

    def __init__(self, g, contents, mp):
        self.g, self.contents, self.mp, self.log = g, contents, mp, None


@contextlib.contextmanager
def mavproxy_on_the_radio(binaries, tmp_path, name, extra_toml=""):
    from test_mavproxy import MavProxy

    socat, gw_dev, gcs_dev = pty_pair(tmp_path, "radio")
    try:
        g = Gateway(
            binaries["gateway"], tmp_path, extra_toml=extra_toml,
            endpoints=f'[[mavlink.endpoints]]\nkind = "serial"\npath = "{gw_dev}"\nbaud = 57600\n',
        )
        contents = seed_logs(g)
        g.start()
        session = RadioSession(g, contents, MavProxy(str(gcs_dev), tmp_path / name, baud=57600))
        try:
            session.mp.wait_for("online system 1", timeout=20)
            session.mp.command("log list")
            session.mp.wait_for("Log 2  numLogs 3 lastLog 2", timeout=20)
            yield session
        finally:
            session.mp.stop()
            session.log = g.stop()
    finally:
        socat.terminate()
        socat.wait(timeout=5)


@pytest.mark.skipif(shutil.which("socat") is None, reason="socat not installed")
def test_mavproxy_log_download_over_the_serial_radio(binaries, tmp_path):
    """At 18 packets a second (40 % of 5760 B/s) the 9000-byte log takes 6 s, the 100 kB one
    a minute: only the first is fetched here, with the telemetry still flowing beside it."""
    from test_mavproxy import read_tlog

    with mavproxy_on_the_radio(binaries, tmp_path, "mavproxy-radio") as r:
        out = tmp_path / "radio1.bin"
        t0 = time.time()
        r.mp.command(f"log download 1 {out}")
        r.mp.wait_for(f"Finished downloading {out}", timeout=40)
        t1 = time.time()
        assert out.read_bytes() == r.contents[1]
        # Paced at 18 packets a second: 2 at once and 98 more take 5.4 s. (The radio's
        # own budget alone would pass the 11 kB in about 2 s.)
        assert t1 - t0 > 5.0, t1 - t0
    # Telemetry kept coming meanwhile: MAVProxy's own tlog has ATTITUDE every second.
    seen = sorted(int(m._timestamp - t0) for m in read_tlog(r.mp.tlog)
                  if m.get_type() == "ATTITUDE" and t0 <= m._timestamp <= t1)
    assert set(range(int(t1 - t0))) <= set(seen), seen


@pytest.mark.skipif(shutil.which("socat") is None, reason="socat not installed")
def test_mavproxy_signs_its_log_download_over_a_signing_radio(binaries, tmp_path):
    """With a key configured the radio requires signing (the default there). MAVProxy without
    the key lists the logs (a read) but its download is refused; with the key (its own
    `signing key PASSPHRASE`, the key being SHA-256 of the passphrase) the download is served,
    signed, byte for byte."""
    import hashlib

    from test_mavproxy import read_tlog

    passphrase = "radio-field-day"
    key_file = tmp_path / "signing.key"
    key_file.write_text(hashlib.sha256(passphrase.encode()).hexdigest() + "\n")
    signing = f'[mavlink.signing]\nkey_file = "{key_file}"\n'
    with mavproxy_on_the_radio(binaries, tmp_path, "mavproxy-signed", signing) as r:
        unsigned = tmp_path / "unsigned.bin"
        r.mp.command(f"log download 1 {unsigned}")
        # Served, it would finish in about 5.5 s (as the signed one below).
        time.sleep(7.0)
        assert "Finished downloading" not in r.mp.output(), r.mp.output()
        assert not unsigned.exists() or unsigned.stat().st_size == 0
        r.mp.command(f"signing key {passphrase}")
        r.mp.wait_for("Setup signing key", timeout=10)
        signed = tmp_path / "signed.bin"
        t0 = time.time()
        r.mp.command(f"log download 1 {signed}")
        r.mp.wait_for(f"Finished downloading {signed}", timeout=40)
        assert signed.read_bytes() == r.contents[1]
        assert time.time() - t0 > 5.0, "not paced for the radio"
    # MAVProxy's tlog (it keeps its own requests, not the LOG_DATA): the refused request
    # went unsigned, the served one signed (incompat flag 0x01).
    asked = [(m._timestamp >= t0, bool(bytes(m.get_msgbuf())[2] & 0x01))
             for m in read_tlog(r.mp.tlog) if m.get_type() == "LOG_REQUEST_DATA"]
    assert asked[0] == (False, False) and (True, True) in asked, asked
    assert "refused: unsigned command" in r.log, r.log


def test_mavsdk_log_files_lists_and_downloads(make_stack, tmp_path):
    from test_mavsdk import connect

    g, server = make_stack()
    # The logs are seeded after start: the listing reads the directory when asked.
    contents = seed_logs(g)

    async def body():
        drone = await connect(server)
        entries = await drone.log_files.get_entries()
        assert [e.id for e in entries] == [0, 1, 2]
        assert [e.size_bytes for e in entries[:2]] == [len(c) for c in contents]
        for i in (0, 1):
            path = tmp_path / f"mavsdk{i}.tlog"
            async for _ in drone.log_files.download_log_file(entries[i], str(path)):
                pass
            assert path.read_bytes() == contents[i]

    asyncio.run(asyncio.wait_for(body(), 90))
