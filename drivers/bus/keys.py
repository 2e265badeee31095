"""Key expressions of the Flotilla bus.

Every key lives under ``flotilla/<site>/``:

==============================  ===============================  ==========================
key                             payload (drivers.bus.messages)   published by
==============================  ===============================  ==========================
``flotilla/<site>/mocap``       MocapFrame                       mocap daemon
``flotilla/<site>/state``       AllocationState                  allocation daemon
``flotilla/<site>/cmd/<boat>``  Command                          allocation daemon
``flotilla/<site>/telemetry/<boat>``  Telemetry                  radio daemon
``flotilla/<site>/alive/<node>`` liveliness token (no payload)   every daemon
``flotilla/<site>/ctl``         CtlRequest -> CtlReply (query)   answered by the daemon
``flotilla/<site>/heartbeat/<node>``  Heartbeat                  every daemon
``flotilla/<site>/operator``    OperatorOrder                    the operator desk (allocation)
``flotilla/<site>/outcome/<boat>``  OperatorOutcome              radio daemon(s)
``flotilla/<site>/switching/setup``   SwitchingSetup             allocation daemon (onboard)
``flotilla/<site>/switching/counts``  SwitchingCounts            allocation daemon (onboard)
``flotilla/<site>/switch/<boat>``     SwitchReport               radio daemon(s) (onboard)
==============================  ===============================  ==========================

Site, boat and node names must be single key-expression chunks; we accept only
``[A-Za-z0-9_-]{1,64}`` (no ``/``, no wildcards ``*``/``$``, no ``?`` or ``#``),
so a name can never widen or break a key.
"""

import re

from .errors import BusNameError

ROOT = "flotilla"
_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
NAME_PATTERN = _NAME            # also the schema's rule for boat names in messages


def check_name(name, what="name"):
    """Return ``name`` if it is a valid key chunk, else raise BusNameError naming ``what``."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise BusNameError(
            f"{what} {name!r} is not a valid bus key chunk "
            "(1-64 characters from A-Z a-z 0-9 _ -)")
    return name


def _base(site):
    return f"{ROOT}/{check_name(site, 'site')}"


def mocap(site):
    return f"{_base(site)}/mocap"


def state(site):
    return f"{_base(site)}/state"


def cmd(site, boat):
    return f"{_base(site)}/cmd/{check_name(boat, 'boat')}"


def telemetry(site, boat):
    return f"{_base(site)}/telemetry/{check_name(boat, 'boat')}"


def alive(site, node):
    return f"{_base(site)}/alive/{check_name(node, 'node')}"


def ctl(site):
    """The daemon's operator-control queryable: a CtlRequest query, CtlReply replies."""
    return f"{_base(site)}/ctl"


def heartbeat(site, node):
    return f"{_base(site)}/heartbeat/{check_name(node, 'node')}"


def operator(site):
    """The operator desk's orders (hold, estop, release) to every radio bridge."""
    return f"{_base(site)}/operator"


def outcome(site, boat):
    """What a radio bridge reports of one boat's operator order."""
    return f"{_base(site)}/outcome/{check_name(boat, 'boat')}"


def outcome_all(site):
    return f"{_base(site)}/outcome/*"


def switching_setup(site):
    """Onboard switching: the configuration for the radio bridges to broadcast."""
    return f"{_base(site)}/switching/setup"


def switching_counts(site):
    """Onboard switching: the live counts X for the radio bridges to broadcast."""
    return f"{_base(site)}/switching/counts"


def switch(site, boat):
    """Onboard switching: a boat's own switch report, from its radio bridge."""
    return f"{_base(site)}/switch/{check_name(boat, 'boat')}"


def switch_all(site):
    return f"{_base(site)}/switch/*"


def heartbeat_all(site):
    return f"{_base(site)}/heartbeat/*"


def all_keys(site):
    """Matches every key of the site (the recorder's subscription)."""
    return f"{_base(site)}/**"


def cmd_all(site):
    """Matches the commands to every boat of the site."""
    return f"{_base(site)}/cmd/*"


def telemetry_all(site):
    """Matches the telemetry of every boat of the site."""
    return f"{_base(site)}/telemetry/*"


def alive_all(site):
    return f"{_base(site)}/alive/*"


def boat_of(key):
    """The boat name of a ``.../cmd/<boat>``, ``.../telemetry/<boat>``, ``.../outcome/<boat>``
    or ``.../switch/<boat>`` key, else None."""
    parts = str(key).split("/")
    if len(parts) == 4 and parts[0] == ROOT and parts[2] in ("cmd", "telemetry", "outcome", "switch") \
            and _NAME.fullmatch(parts[3]):
        return parts[3]
    return None
