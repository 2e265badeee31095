"""``flotilla keygen PATH``: a new fleet signing key, readable by its owner only."""

import hashlib
import os
import secrets

from ..errors import UsageError

NAME = "keygen"
HELP = "write a new 32-byte MAVLink 2 signing key for a fleet (mode 0600, never overwrites)"
DESCRIPTION = """\
Write a new fleet key: 32 random bytes from the operating system's generator
(Python's secrets module), in a file only its owner may read or write (mode
0600, created so: never readable by anyone else, not even for a moment).
An existing file is never overwritten: a new key means provisioning every
boat again, so remove the old one yourself if that is what you want.

The key goes to a boat over a wired link only, never over the air:

  flotilla keygen ~/.flotilla/tank.key
  flotilla onboard deploy --port /dev/ttyUSB0 --mission config/missions/tank_experiment.yaml \\
      --boat boat1 --key-file ~/.flotilla/tank.key        (USB: the boat's own serial port)
  flotilla run config/missions/tank_experiment.yaml --key ~/.flotilla/tank.key

The daemon refuses a key file that group or others may read. The printed
fingerprint (the first 8 hex digits of the key's SHA-256) tells two copies
apart without showing the key.
"""

def add_arguments(parser):
    parser.add_argument("path", metavar="PATH", help="the key file to create (its folder must exist)")


def fingerprint(key):
    return hashlib.sha256(key).hexdigest()[:8]


def write_key(path, key=None):
    """Create ``path`` with mode 0600 holding ``key`` (fresh random bytes when None)."""
    from ..daemon.hardware import KEY_BYTES     # the one the daemon reads back
    key = secrets.token_bytes(KEY_BYTES) if key is None else bytes(key)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o600)
    except FileExistsError:
        raise UsageError(f"{path}: exists; a new key would need every boat provisioned again, "
                         "so it is not overwritten (remove it first if you mean it)") from None
    except OSError as err:
        raise UsageError(f"{path}: cannot create: {err.strerror}") from None
    try:
        os.write(fd, key)
        os.fsync(fd)
    finally:
        os.close(fd)
    return key


def run(args):
    key = write_key(args.path)
    print(f"wrote a {len(key)}-byte fleet key to {args.path} (mode 0600, fingerprint {fingerprint(key)})")
    return 0
