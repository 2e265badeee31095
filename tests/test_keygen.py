"""``flotilla keygen``: a fresh key, owner-only from its creation, never overwritten, read by the daemon."""

import os
import stat

from ground_station.cli import main
from ground_station.commands.keygen import fingerprint
from ground_station.daemon.hardware import read_key


def test_keygen_writes_an_owner_only_key_the_daemon_accepts(tmp_path, capsys):
    path = tmp_path / "fleet.key"
    old = os.umask(0)                 # the most permissive umask: the mode must not follow it
    try:
        assert main(["keygen", str(path)]) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key = read_key(path)
    assert len(key) == 32
    assert f"fingerprint {fingerprint(key)}" in capsys.readouterr().out


def test_two_keys_differ_and_an_existing_file_is_never_overwritten(tmp_path, capsys):
    a, b = tmp_path / "a.key", tmp_path / "b.key"
    assert main(["keygen", str(a)]) == 0 and main(["keygen", str(b)]) == 0
    assert a.read_bytes() != b.read_bytes()
    before = a.read_bytes()
    capsys.readouterr()
    assert main(["keygen", str(a)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists" in err
    assert a.read_bytes() == before


def test_the_daemon_refuses_a_key_others_can_read(tmp_path, capsys):
    path = tmp_path / "fleet.key"
    assert main(["keygen", str(path)]) == 0
    path.chmod(0o644)
    import pytest

    from ground_station.errors import UsageError
    with pytest.raises(UsageError, match="lets group or others read it"):
        read_key(path)


def test_a_folder_that_does_not_exist_is_one_line(tmp_path, capsys):
    assert main(["keygen", str(tmp_path / "nope" / "k.key")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot create" in err
