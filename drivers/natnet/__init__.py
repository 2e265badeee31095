"""NatNet (OptiTrack Motive) streaming: wire format, client, virtual server.

Written from the NatNet SDK's documented packet layouts for NatNet 3.0-4.1;
see docs/mocap.md. Poses in the mission's tank frame come from
``drivers.mocap`` (``open_mocap("natnet", ...)``).
"""

from .client import NatNetClient, NatNetError, NatNetTimeout
from .frame import FrameOfData, RigidBodySample, pack_frame, parse_frame
from .messages import ServerInfo, pack_server_info, parse_server_info, split_packet
from .modeldef import ModelDefs, RigidBodyDescription, pack_model_defs, parse_model_defs
from .server import BodyState, VirtualNatNetServer
from .wire import ParseError

__all__ = [
    "BodyState", "FrameOfData", "ModelDefs", "NatNetClient", "NatNetError", "NatNetTimeout",
    "ParseError", "RigidBodyDescription", "RigidBodySample", "ServerInfo", "VirtualNatNetServer",
    "pack_frame", "pack_model_defs", "pack_server_info", "parse_frame", "parse_model_defs",
    "parse_server_info", "split_packet",
]
