"""`flotilla radio probe` end to end: CLI -> pyserial -> pty -> virtual XBee module."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.xbee.probe import SilentModuleError, probe_module
from drivers.xbee.serial_link import XBeeSerialLink
from drivers.xbee.virtual_module import VirtualXBeeModule
from ground_station.cli import main

FLOTILLA = str(Path(sys.executable).with_name("flotilla"))


def probe(*args):
    return main(["radio", "probe", *args])


def test_probe_prints_decoded_settings(capsys):
    with VirtualXBeeModule(0x0013A20041B7C3D4, node_id="GROUND", pan_id=0x1234, channel=0x0F,
                           firmware=0x10EF, hardware=0x1744) as vm:
        assert probe("--port", vm.port) == 0
    out = capsys.readouterr().out
    assert "0013A20041B7C3D4" in out
    assert "'GROUND'" in out
    assert "0x1234" in out
    assert "0x0F (2425 MHz)" in out
    assert "API mode 2 (escaped)" in out
    assert "57600 baud (BD=6)" in out
    assert "10EF" in out
    assert "XBee Series 1" in out
    assert "warning" not in out


def test_probe_json_zigbee_mode1_9600():
    with VirtualXBeeModule(0x0013A200DEADBEEF, module="xbee-zigbee", api_mode=1, baud=9600,
                           node_id="Z") as vm:
        proc = subprocess.run([FLOTILLA, "radio", "probe", "--port", vm.port, "--baud", "9600",
                               "--api-mode", "1", "--module", "xbee-zigbee", "--json"],
                              capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["address64"] == "0013A200DEADBEEF"
    s = result["settings"]
    assert s["AP"]["value"] == 1 and s["BD"]["value"] == 9600 and s["NI"]["value"] == "Z"
    assert len(s["ID"]["raw"]) == 16  # Zigbee PAN id is 64-bit
    assert "AI" in s and "MM" not in s  # optional commands the module does not know are absent
    assert result["missing"] == [] and result["warnings"] == []


def test_probe_warns_on_16bit_address_and_mode_mismatch(capsys):
    with VirtualXBeeModule(api_mode=1, my16=0x0005) as vm:
        assert probe("--port", vm.port, "--api-mode", "2") == 0
    out = capsys.readouterr().out
    assert "MY=0x0005" in out
    assert "use --api-mode 1" in out


def run_cli(*args):
    return subprocess.run([FLOTILLA, "radio", "probe", *args], capture_output=True, text=True,
                          timeout=60)


def one_line_error(proc):
    assert proc.returncode == 1
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    return lines[0]


def inproc_error(capsys, *args):
    """Same checks as one_line_error, running main() in this process (faster)."""
    assert probe(*args) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    return lines[0]


def test_absent_port():
    line = one_line_error(run_cli("--port", "/dev/ttyFLOTILLA-absent"))
    assert line.startswith("flotilla radio: serial port /dev/ttyFLOTILLA-absent: no such device")


def test_silent_port():
    with VirtualXBeeModule(silent=True) as vm:
        line = one_line_error(run_cli("--port", vm.port, "--timeout", "0.3"))
    assert "no AT response within 0.3 s at 57600 baud" in line
    assert "AP=0 transparent mode" in line and "--baud" in line


def test_wrong_baud_is_silent(capsys):
    with VirtualXBeeModule(baud=115200) as vm:
        line = inproc_error(capsys, "--port", vm.port, "--timeout", "0.3")
    assert "no AT response" in line


def test_garbled_answer_hints_at_mode_or_baud():
    # A raw pty that answers every write with noise, as a wrong baud rate looks.
    master, slave = os.openpty()
    try:
        with pytest.raises(SilentModuleError) as err:
            with XBeeSerialLink(os.ttyname(slave)) as link:
                os.write(master, bytes(range(0x80, 0xC0)))
                probe_module(link, timeout_s=0.3)
        assert "bytes arrived but did not decode" in str(err.value)
    finally:
        os.close(master)
        os.close(slave)


def test_busy_port(capsys):
    with VirtualXBeeModule() as vm, XBeeSerialLink(vm.port):
        line = inproc_error(capsys, "--port", vm.port)
    assert "busy" in line


def test_not_a_serial_port(tmp_path, capsys):
    f = tmp_path / "plain.txt"
    f.write_text("x")
    assert "not a serial port" in inproc_error(capsys, "--port", str(f))


def test_help_teaches():
    proc = subprocess.run([FLOTILLA, "radio", "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    assert "flotilla radio probe --port /dev/ttyUSB0" in proc.stdout
    bad = subprocess.run([FLOTILLA, "radio", "probe", "--port", "x", "--api-mode", "3"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2


def test_probe_warns_when_module_family_contradicts_hardware(capsys):
    # An XBee Series 1 (HV 0x17xx) only runs 802.15.4 firmware: --module xbee-zigbee is wrong.
    with VirtualXBeeModule(hardware=0x1746) as vm:
        assert probe("--port", vm.port, "--module", "xbee-zigbee") == 0
        assert probe("--port", vm.port, "--module", "xbee-802.15.4") == 0
    first, second = capsys.readouterr().out.split("XBee on ")[1:]
    assert "warning: HV says XBee Series 1" in first and "use --module xbee-802.15.4" in first
    assert "warning" not in second
