"""A `flotilla run` refused at its start leaves no recording behind.

The log's writability is checked at the start (a directory or an unwritable
path is one line) without leaving the file; a hardware start refused for its
key (radio.signing on, no --key) is refused before the recorder opens it.
Before this, every refused start left an empty or header-only MCAP in runs/.
"""

from ground_station.cli import main

TANK = "config/missions/tank_experiment.yaml"


def test_a_start_refused_for_its_key_leaves_no_log(tmp_path, capsys):
    log = tmp_path / "runs" / "refused.mcap"
    rc = main(["run", TANK, "--log", str(log), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "radio.signing is on" in err
    assert not log.exists()
    assert log.parent.is_dir()            # made by the writability check, which is kept


def test_an_unwritable_log_is_still_one_line(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    (ro / "x").write_text("")
    rc = main(["run", TANK, "--sim", "--log", str(ro / "x" / "a.mcap"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "cannot write" in err[0]


def test_an_existing_log_is_not_removed_by_the_check(tmp_path, capsys):
    log = tmp_path / "kept.mcap"
    log.write_bytes(b"earlier")
    rc = main(["run", TANK, "--log", str(log), "--quiet"])
    capsys.readouterr()
    assert rc == 2 and log.read_bytes() == b"earlier"
