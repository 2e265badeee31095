"""The virtual air of the lockstep HIL: UART lines, the 802.15.4 channel, XBee modules.

See docs/air.md. ``Air`` is the entry point; ``add_module`` gives a
``LockstepModule`` with ``host_write`` / ``host_read`` / ``serial()``.
"""

from .air import Air, AirError
from .faults import AirFaultError
from .module import LockstepModule
from .uart import UartLine, exact_pair

__all__ = ["Air", "AirError", "AirFaultError", "LockstepModule", "UartLine", "exact_pair"]
