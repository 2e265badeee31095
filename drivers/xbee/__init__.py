"""XBee API-mode radio driver: frames, stream decoder, serial link, virtual module.

``frames`` is pure (no I/O) and is the byte-exact reference the onboard
MicroPython framing is tested against.
"""
