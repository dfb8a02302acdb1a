"""Shared fixtures for the gateway's real-process tests (pymavlink against the built binary).

The release binaries are built once per session (`cargo build --release -p gateway --bins`).
Each gateway runs with a config written to a temporary directory whose endpoints use ports
picked free just before start: a UDP server and a TCP server on 127.0.0.1.
"""

import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")  # pymavlink sends MAVLink 2 (must precede the import)
from pymavlink import mavutil  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
# Where cargo puts the binaries: CARGO_TARGET_DIR if set (relative to the repo), else target/.
RELEASE = (ROOT / os.environ.get("CARGO_TARGET_DIR", "target")).resolve() / "release"


@pytest.fixture(scope="session")
def binaries():
    """Builds the gateway binaries once; returns a dict name -> path."""
    subprocess.run(
        ["cargo", "build", "--release", "-p", "gateway", "--bins"],
        cwd=ROOT,
        check=True,
    )
    return {
        "gateway": RELEASE / "gateway",
        "sensorhead-sim": RELEASE / "sensorhead-sim",
    }


def free_port(kind=socket.SOCK_DGRAM):
    """A port the kernel says is free now (bound and released at once)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pty_pair(tmp_path, name):
    """A socat pseudo-terminal pair `<name>-a` / `<name>-b` in `tmp_path` (a serial line):
    (the socat process, path a, path b)."""
    a, b = tmp_path / f"{name}-a", tmp_path / f"{name}-b"
    p = subprocess.Popen(
        ["socat", f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"],
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 5
    while not (a.exists() and b.exists()):
        assert time.time() < deadline, "socat did not create the ptys"
        time.sleep(0.05)
    return p, a, b


class Gateway:
    """One running gateway process."""

    def __init__(self, binary, workdir, extra_toml="", head_toml="[head.sim]\n", endpoints=None):
        self.binary = binary
        self.workdir = Path(workdir)
        self.udp_port = free_port(socket.SOCK_DGRAM)
        self.tcp_port = free_port(socket.SOCK_STREAM)
        eps = endpoints
        if eps is None:
            eps = (
                f'[[mavlink.endpoints]]\nkind = "udp-server"\nbind = "127.0.0.1:{self.udp_port}"\n\n'
                f'[[mavlink.endpoints]]\nkind = "tcp-server"\nbind = "127.0.0.1:{self.tcp_port}"\n'
            )
        self.config = self.workdir / f"gateway-{self.udp_port}.toml"
        # Every gateway records a tlog; keep it in the test's directory unless the test says.
        self.tlog_dir = self.workdir / f"tlogs-{self.udp_port}"
        if "[tlog]" not in extra_toml:
            extra_toml += f'\n[tlog]\ndirectory = "{self.tlog_dir}"\n'
        self.config.write_text(head_toml + "\n" + extra_toml + "\n" + eps)
        self.log_path = self.workdir / f"gateway-{self.udp_port}.log"
        self.proc = None

    def start(self):
        self.log = open(self.log_path, "w")
        env = dict(os.environ, RUST_LOG=os.environ.get("GATEWAY_TEST_LOG", "info"), NO_COLOR="1")
        self.proc = subprocess.Popen(
            [str(self.binary), "--config", str(self.config)],
            stdout=self.log,
            stderr=subprocess.STDOUT,
            env=env,
        )
        deadline = time.time() + 20
        while time.time() < deadline:
            assert self.proc.poll() is None, self.read_log()
            if "gateway running" in self.read_log():
                # The TCP listener is bound before "gateway running" is logged.
                return self
            time.sleep(0.05)
        raise AssertionError("gateway did not start:\n" + self.read_log())

    def read_log(self):
        return self.log_path.read_text() if self.log_path.exists() else ""

    def stop(self):
        """Ctrl-C; waits for a clean exit; returns the log."""
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                rc = self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                raise AssertionError("gateway did not stop on SIGINT:\n" + self.read_log())
            assert rc == 0, f"exit {rc}:\n" + self.read_log()
        if hasattr(self, "log"):
            self.log.close()
        return self.read_log()

    def udp_client(self, source_system=255, source_component=190):
        """A pymavlink UDP client of the gateway's UDP server (announces itself at once)."""
        m = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{self.udp_port}",
            source_system=source_system,
            source_component=source_component,
            dialect="development",
        )
        gcs_heartbeat(m)
        return m

    def tcp_client(self, source_system=254, source_component=190):
        m = mavutil.mavlink_connection(
            f"tcp:127.0.0.1:{self.tcp_port}",
            source_system=source_system,
            source_component=source_component,
            dialect="development",
        )
        gcs_heartbeat(m)
        return m


def require_signing(workdir, key):
    """Writes `key` to a key file in `workdir`; returns the gateway config for it and one
    UDP server that requires signing: (extra_toml, endpoints, port)."""
    key_file = Path(workdir) / "signing.key"
    key_file.write_text(key.hex() + "\n")
    port = free_port()
    return (
        f'[mavlink.signing]\nkey_file = "{key_file}"\n',
        f'[[mavlink.endpoints]]\nkind = "udp-server"\nbind = "127.0.0.1:{port}"\nsigning = "require"\n',
        port,
    )


def gcs_heartbeat(m):
    m.mav.heartbeat_send(
        mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
    )


def recv(m, types, timeout=3.0, cond=None):
    """The next message of `types` (a name or list) satisfying `cond`, or None."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = m.recv_match(type=types, blocking=True, timeout=max(0.01, deadline - time.time()))
        if msg is None:
            continue
        if msg.get_type() == "BAD_DATA":
            continue
        if cond is None or cond(msg):
            return msg
    return None


def outputs_and_rc_of_one_frame(receive, count, seconds=8.0):
    """`count` pairs (SERVO_OUTPUT_RAW, RC_CHANNELS) of the same 20 ms head frame: what the
    head drove and what its receiver read in that cycle. `receive(timeout)` returns the next
    message (of any type) or None; the two may arrive in either order."""
    servo, rc, pairs = {}, {}, []
    deadline = time.time() + seconds
    while len(pairs) < count and time.time() < deadline:
        msg = receive(0.5)
        if msg is None:
            continue
        if msg.get_type() == "SERVO_OUTPUT_RAW":
            frame = msg.time_usec // 20000
            servo[frame] = msg
        elif msg.get_type() == "RC_CHANNELS":
            frame = msg.time_boot_ms * 1000 // 20000
            rc[frame] = msg
        else:
            continue
        if frame in servo and frame in rc:
            pairs.append((servo.pop(frame), rc.pop(frame)))
    assert len(pairs) >= count, f"only {len(pairs)} frames with both messages in {seconds} s"
    return pairs


def outputs_follow_the_receiver(receive, outputs, count=3):
    """Outputs `outputs` (1-based) equal the receiver's channels in `count` head frames."""
    for s, r in outputs_and_rc_of_one_frame(receive, count):
        for n in outputs:
            assert getattr(s, f"servo{n}_raw") == getattr(r, f"chan{n}_raw"), (n, s, r)


@pytest.fixture
def gateway(binaries, tmp_path):
    """A started gateway with the embedded simulated head; stopped (cleanly) after the test."""
    started = []

    def make(**kw):
        g = Gateway(binaries["gateway"], tmp_path, **kw).start()
        started.append(g)
        return g

    yield make
    for g in started:
        g.stop()
