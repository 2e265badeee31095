"""The Zenoh bus between Flotilla processes: config, key expressions, message schema, sessions.

See docs/bus.md. Modules: ``config`` (BusConfig from a mission's ``bus``
section -> zenoh.Config), ``keys`` (``flotilla/<site>/...`` key expressions),
``messages`` (versioned binary schema, encode/decode), ``session`` (Bus,
Publisher, Subscriber with readiness and a blocking ``recv(timeout_s)``).
"""

from . import keys
from .config import BusConfig, bus_config_from_mission
from .errors import BusConfigError, BusError, BusNameError, BusTimeout, DecodeError, EncodeError
from .messages import (OPERATOR_ORDER_KINDS, ORDER_KINDS, SCHEMA_VERSION, AllocationState, BoatOutcome,
                       Command, CtlReply, CtlRequest, Heartbeat, MessageType, MocapFrame, OperatorOrder,
                       OperatorOutcome, Order, Pose, SwitchEdge, SwitchingCounts, SwitchingSetup,
                       SwitchReport, Telemetry, decode, encode)
from .session import Bus, Publisher, Received, Subscriber, free_loopback_endpoint, open_listening

__all__ = [
    "keys", "BusConfig", "bus_config_from_mission",
    "BusConfigError", "BusError", "BusNameError", "BusTimeout", "DecodeError", "EncodeError",
    "ORDER_KINDS", "SCHEMA_VERSION", "AllocationState", "BoatOutcome", "Command", "CtlReply",
    "CtlRequest", "Heartbeat", "MessageType", "MocapFrame", "Order", "Pose", "Telemetry",
    "OPERATOR_ORDER_KINDS", "OperatorOrder", "OperatorOutcome", "SwitchEdge", "SwitchingCounts",
    "SwitchingSetup", "SwitchReport",
    "decode", "encode",
    "Bus", "Publisher", "Received", "Subscriber", "free_loopback_endpoint", "open_listening",
]
