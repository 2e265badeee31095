"""The bus is not reachable from the network unless a mission says so (issue 11).

A Flotilla process on the default bus section listens on 127.0.0.1 only and
announces nothing (multicast scouting off). Proved three ways, from outside
the process: the kernel's own socket table (every listening TCP socket of the
port is bound to 127.0.0.1, and nothing holds zenoh's scouting port 7446), a
connection to each of this host's other addresses is refused, and a zenoh
peer that dials one of them never gets a session.
"""

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.bus import Bus, BusConfig

ROOT = Path(__file__).resolve().parents[1]
SITE = "exposure_test"
SCOUTING_PORT = 7446       # zenoh's multicast scouting port


def _proc_net(name, port):
    """Local (address, port) of the sockets in /proc/net/NAME with that port; LISTEN only for tcp."""
    out = []
    for line in Path(f"/proc/net/{name}").read_text().splitlines()[1:]:
        f = line.split()
        addr, p = f[1].split(":")
        if int(p, 16) != port or (name.startswith("tcp") and f[3] != "0A"):
            continue
        out.append(addr)
    return out


def other_addresses():
    """This host's IPv4 addresses other than 127.0.0.1 (and 127.0.0.2, always there on Linux's lo)."""
    found = {"127.0.0.2"}
    try:
        text = subprocess.run(["ip", "-4", "-o", "addr"], capture_output=True, text=True, timeout=5).stdout
        for line in text.splitlines():
            parts = line.split()
            found.add(parts[parts.index("inet") + 1].split("/")[0])
    except (OSError, ValueError, subprocess.SubprocessError):
        pass
    found.discard("127.0.0.1")
    return sorted(found)


@pytest.fixture
def bus():
    """A Bus on the default section's listen host (a free port instead of 7447)."""
    default = BusConfig.from_section({}).listen[0]            # "tcp/HOST:PORT"
    host = default.split("/", 1)[1].rsplit(":", 1)[0]
    with socket.socket() as s:
        s.bind((host, 0))
        port = s.getsockname()[1]
    b = Bus(BusConfig.from_section({"listen": [f"tcp/{host}:{port}"]}), site=SITE).open()
    try:
        yield b
    finally:
        b.close()


def _port(b):
    return int(b.config.listen[0].rsplit(":", 1)[1])


def test_the_default_bus_section_listens_on_loopback_only():
    assert BusConfig.from_section({}).listen == ("tcp/127.0.0.1:7447",)


def test_the_kernel_shows_only_a_loopback_listener_and_no_scouting_socket(bus):
    port = _port(bus)
    tcp = _proc_net("tcp", port) + _proc_net("tcp6", port)
    assert tcp == ["0100007F"]                    # 127.0.0.1, and nothing on 0.0.0.0 or ::
    assert _proc_net("udp", SCOUTING_PORT) == [] and _proc_net("udp6", SCOUTING_PORT) == []


@pytest.mark.parametrize("address", other_addresses())
def test_a_peer_on_another_address_is_refused(bus, address):
    port = _port(bus)
    with socket.create_connection(("127.0.0.1", port), timeout=2):
        pass                                      # the port is open, on loopback
    with pytest.raises(ConnectionRefusedError):
        socket.create_connection((address, port), timeout=2).close()


def test_a_zenoh_peer_dialing_another_address_gets_no_session(bus):
    address = other_addresses()[-1]               # the lab-facing one when the host has it
    endpoint = f"tcp/{address}:{_port(bus)}"
    proc = subprocess.run([sys.executable, "-m", "drivers.bus", "echo", "--site", SITE, "--boat", "b1",
                           "--connect", endpoint, "--count", "1", "--idle-timeout", "1",
                           "--ready-timeout", "2"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert proc.stderr.strip().count("\n") == 0 and proc.stderr.strip(), proc.stderr
