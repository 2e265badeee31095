"""``flotilla mocap watch`` end to end against the virtual NatNet server."""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from ground_station.cli import main
from drivers.natnet.server import BodyState, VirtualNatNetServer

ROOT = Path(__file__).resolve().parents[1]
NAMES = {1: "boat1", 2: "boat2", 9: "spare"}


def poses(t_s):
    return {1: BodyState.from_tank(1.0, 0.75, math.radians(90)),
            2: BodyState.from_tank(3.5, 2.25, math.radians(-45), tracking_valid=False)}


@pytest.fixture
def server():
    with VirtualNatNetServer(NAMES, poses, version="4.1", rate_hz=400) as srv:
        yield srv


def test_watch_text(server, capsys):
    rc = main(["mocap", "watch", "--server", "127.0.0.1", "--command-port", str(server.command_port),
               "--frames", "40", "--unicast"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "Motive 3.1.0.0" in out and "NatNet 4.1" in out and "unicast" in out
    assert "frames     40 in" in out and "dropped    0" in out
    lines = {ln.split()[1]: ln.split() for ln in out.splitlines() if ln.strip()[:1].isdigit()}
    assert lines["boat1"][2:6] == ["1.000", "0.750", "90.0", "tracked"]
    assert lines["boat2"][2:6] == ["3.500", "2.250", "-45.0", "LOST"]
    assert lines["boat2"][6] == "0/40"
    assert lines["spare"][5] == "absent"        # described by Motive, never in a frame


def test_watch_json_rate_and_poses(server, capsys):
    rc = main(["mocap", "watch", "--command-port", str(server.command_port), "--frames", "80", "--json"])
    assert rc == 0
    out = capsys.readouterr().out
    report = json.loads(out)
    assert out.count("\n") == 1
    assert report["frames"] == 80 and report["transport"] == "unicast"
    assert report["server"]["natnet_version"] == "4.1.0.0"
    assert 200 < report["rate_hz"] < 600
    assert report["stream_rate_hz"] == pytest.approx(400, rel=0.05)
    assert report["dropped"] == 0 and report["missed_frames"] == 0
    bodies = {b["id"]: b for b in report["rigid_bodies"]}
    assert bodies[1]["name"] == "boat1" and bodies[1]["tracked"] is True
    assert (bodies[1]["x_m"], bodies[1]["y_m"]) == pytest.approx((1.0, 0.75))
    assert bodies[1]["yaw_rad"] == pytest.approx(math.pi / 2)
    assert bodies[2]["tracked"] is False and bodies[2]["valid_frames"] == 0
    assert bodies[9]["frames"] == 0 and bodies[9]["x_m"] is None


def test_watch_seconds_multicast_with_mission(tmp_path, capsys):
    with VirtualNatNetServer(NAMES, poses, version="3.1", rate_hz=300, transport="multicast") as srv:
        mission = yaml.safe_load((ROOT / "config/missions/tank_experiment.yaml").read_text())
        mission["mocap"].update(command_port=srv.command_port, data_port=srv.data_port)
        path = tmp_path / "m.yaml"
        path.write_text(yaml.safe_dump(mission))
        rc = main(["mocap", "watch", "--mission", str(path), "--seconds", "0.3", "--json"])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    assert report["transport"] == "multicast" and report["multicast_group"] == "239.255.42.99"
    assert report["seconds"] >= 0.3 and report["frames"] > 30
    bodies = {b["id"]: b for b in report["rigid_bodies"]}
    assert bodies[1]["boat"] == "boat1" and bodies[2]["boat"] == "boat2"


def test_watch_nothing_answers(capsys):
    import socket

    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    port = silent.getsockname()[1]
    try:
        rc = main(["mocap", "watch", "--command-port", str(port), "--timeout", "0.3"])
    finally:
        silent.close()
    err = capsys.readouterr().err
    assert rc == 4
    assert err.count("\n") == 1 and err.startswith("flotilla mocap: no answer to NAT_CONNECT")
    assert f"127.0.0.1 command port {port}" in err and "streaming settings" in err


def test_watch_answers_but_streams_nothing(capsys):
    with VirtualNatNetServer(NAMES, poses, rate_hz=0.01) as srv:   # one frame, before we connect
        rc = main(["mocap", "watch", "--command-port", str(srv.command_port), "--timeout", "0.3"])
    err = capsys.readouterr().err
    assert rc == 4 and err.count("\n") == 1
    assert "answered (NatNet 4.1) but no frame of data arrived" in err


def test_watch_flags_are_checked(capsys):
    with pytest.raises(SystemExit) as e:
        main(["mocap", "watch", "--unicast", "--multicast"])
    assert e.value.code == 2
    assert main(["mocap", "watch", "--command-port", "1511", "--data-port", "1511"]) == 2
    assert "must differ" in capsys.readouterr().err


def test_installed_flotilla_executable(server):
    exe = shutil.which("flotilla", path=str(Path(sys.executable).parent))
    assert exe, "the flotilla console script is installed in the venv"
    proc = subprocess.run([exe, "mocap", "watch", "--command-port", str(server.command_port),
                           "--frames", "20", "--json"], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["frames"] == 20
    assert {b["name"] for b in report["rigid_bodies"]} == set(NAMES.values())


def _stop_streaming_after(srv, delay_s, resume_after_s=None):
    import threading
    import time

    def go():
        time.sleep(delay_s)
        srv.streaming = False
        if resume_after_s is not None:
            time.sleep(resume_after_s)
            srv.streaming = True
    t = threading.Thread(target=go, daemon=True)
    t.start()
    return t


def test_watch_says_so_when_the_stream_dies_inside_the_window(capsys):
    # Motive stops broadcasting 0.3 s into a 1.5 s window and still answers commands:
    # the frames that came have a fine rate, but the watch must not call that healthy
    with VirtualNatNetServer(NAMES, poses, rate_hz=120) as srv:
        t = _stop_streaming_after(srv, 0.3)
        rc = main(["mocap", "watch", "--command-port", str(srv.command_port), "--seconds", "1.5",
                   "--json"])
        t.join()
    cap = capsys.readouterr()
    report = json.loads(cap.out)
    assert rc == 4
    assert cap.err.count("\n") == 1 and "the stream went silent for" in cap.err
    assert len(report["gaps"]) == 1
    gap = report["gaps"][0]
    assert gap["from_s"] < 0.5 and gap["length_s"] > 0.9
    assert report["window_rate_hz"] < 0.5 * report["rate_hz"]


def test_watch_reports_a_silence_that_ends_before_the_window_does(capsys):
    with VirtualNatNetServer(NAMES, poses, rate_hz=120) as srv:
        t = _stop_streaming_after(srv, 0.2, resume_after_s=0.5)
        rc = main(["mocap", "watch", "--command-port", str(srv.command_port), "--seconds", "1.2"])
        t.join()
    cap = capsys.readouterr()
    assert rc == 4
    warn = [ln for ln in cap.out.splitlines() if ln.startswith("warning")]
    assert len(warn) == 1 and "no frame for 0." in warn[0] and "did not come back" not in warn[0]


def test_a_steady_stream_has_no_gaps(server, capsys):
    rc = main(["mocap", "watch", "--command-port", str(server.command_port), "--seconds", "0.5",
               "--json"])
    report = json.loads(capsys.readouterr().out)
    assert rc == 0 and report["gaps"] == [] and report["window_rate_hz"] > 200
