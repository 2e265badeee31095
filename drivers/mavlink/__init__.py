"""MAVLink 2 for Flotilla: the one dialect (flotilla.xml), its generated
bindings, a byte-stream endpoint, and the message constructors.

``dialect()`` returns the pymavlink module generated from ``flotilla.xml``
(``MAVLink`` class, ``MAVLink_*_message`` classes with ``crc_extra``, enum
constants). It is generated on first call into a cache (see ``codegen``).
"""

from pathlib import Path

DIALECT_XML = Path(__file__).resolve().parent / "flotilla.xml"

__all__ = ["dialect", "DIALECT_XML"]


_DIALECT = None


def dialect():
    """The generated pymavlink module of drivers/mavlink/flotilla.xml.

    Generated (or found in the cache) on the first call of the process; later
    calls return the same module object.
    """
    global _DIALECT
    if _DIALECT is None:
        from .codegen import load_dialect

        _DIALECT = load_dialect()
    return _DIALECT
