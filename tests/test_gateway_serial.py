"""The serial path end to end: sensorhead-sim on one end of a pseudo-terminal pair, the
gateway's head link on the other; a pymavlink client on a second pty pair as the radio modem."""

import shutil
import subprocess

import pytest
from pymavlink import mavutil

from conftest import Gateway, gcs_heartbeat, pty_pair, recv

ML = mavutil.mavlink

pytestmark = pytest.mark.skipif(shutil.which("socat") is None, reason="socat not installed")


def test_serial_head_and_serial_radio(binaries, tmp_path):
    procs = []
    try:
        sock_head, head_dev, gw_head_dev = pty_pair(tmp_path, "head")
        sock_radio, gw_radio_dev, gcs_dev = pty_pair(tmp_path, "radio")
        procs += [sock_head, sock_radio]
        sim = subprocess.Popen(
            [str(binaries["sensorhead-sim"]), "--endpoint", f"serial:{head_dev}:115200"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        procs.append(sim)
        g = Gateway(
            binaries["gateway"],
            tmp_path,
            head_toml=f'[head]\nlink = "serial:{gw_head_dev}:115200"\n',
            endpoints=f'[[mavlink.endpoints]]\nkind = "serial"\npath = "{gw_radio_dev}"\nbaud = 57600\n',
        ).start()
        try:
            m = mavutil.mavlink_connection(str(gcs_dev), baud=57600, source_system=255, dialect="development")
            gcs_heartbeat(m)
            hb = recv(m, "HEARTBEAT", timeout=5, cond=lambda h: h.get_srcSystem() == 1)
            assert hb is not None and hb.type == ML.MAV_TYPE_FIXED_WING
            # Telemetry from the serial head: GPS and attitude flow.
            assert recv(m, "ATTITUDE", timeout=5) is not None
            sys_status = recv(m, "SYS_STATUS", timeout=5)
            assert sys_status is not None
            # Commands answered over the radio, also after garbage on the serial line.
            m.write(b"\xfe\x05noise\xfd\xff" * 10)
            m.mav.command_long_send(1, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0)
            ack = recv(m, "COMMAND_ACK", timeout=3, cond=lambda a: a.command == 31337)
            assert ack is not None and ack.result == ML.MAV_RESULT_UNSUPPORTED
        finally:
            log = g.stop()
        assert "bad MAVLink input" in log
    finally:
        for p in procs:
            p.terminate()
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
