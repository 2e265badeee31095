"""CPython stand-ins for the MicroPython built-ins the onboard code uses.

Host/test layer only (never deployed).  ``install()`` puts a module named
``micropython`` with ``const`` into ``sys.modules`` (there is deliberately no
top-level micropython.py that could shadow the real one), and this module's
``ticks_add`` / ``ticks_diff`` follow MicroPython's definition with the
period of 32-bit boards, 2**30 ms.
"""

import sys
import types

TICKS_PERIOD = 1 << 30
_HALF = TICKS_PERIOD // 2
_MASK = TICKS_PERIOD - 1


def const(x):
    return x


def ticks_add(ticks, delta):
    return (ticks + delta) & _MASK


def ticks_diff(end, start):
    # ((end - start + _HALF) & _MASK) - _HALF with the constants written out: the HIL's
    # host boats call it some 16,000 times a simulated second at 50 boats
    return ((end - start + 0x20000000) & 0x3FFFFFFF) - 0x20000000


assert (_HALF, _MASK) == (0x20000000, 0x3FFFFFFF)


def install():
    if "micropython" in sys.modules and getattr(sys.modules["micropython"], "_flotilla_shim", False):
        return
    if sys.implementation.name == "micropython":
        return
    mod = types.ModuleType("micropython")
    mod.const = const
    mod._flotilla_shim = True
    sys.modules["micropython"] = mod
