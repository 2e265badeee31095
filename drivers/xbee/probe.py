"""Read an XBee module's identity and settings with local AT commands.

:func:`probe_module` asks, in order, the required commands ``SH SL NI ID CH
AP BD VR HV`` and the optional ``MY CE MM RR PL NP AI`` (a module that does not
know an optional command answers "invalid command"; that is reported as
absent, not as an error).  Values are decoded for people:

* ``BD``: index 0..8 -> 1200 ... 230400 baud; larger values are the rate itself;
* ``AP``: 0 transparent, 1 API, 2 API with escaping;
* ``CH``: 802.15.4 channel 11..26 -> 2405 + 5 (CH - 11) MHz;
* ``HV``: hardware family from its high byte (Series 1, S2C, XBee 3 ...).

A module that does not answer the first command within the timeout raises
:class:`SilentModuleError` with the likely causes.
"""

from __future__ import annotations

from .link import RadioError

# BD index -> baud (index 8, 230400, on XBee 3 / S2C; larger BD values are the rate itself).
BD_RATES = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400)

REQUIRED = ("SH", "SL", "NI", "ID", "CH", "AP", "BD", "VR", "HV")
OPTIONAL = ("MY", "CE", "MM", "RR", "PL", "NP", "AI")

AP_TEXT = {0: "transparent mode (AT): no API frames",
           1: "API mode 1 (no escaping)",
           2: "API mode 2 (escaped)"}

# High byte of HV -> family (2.4 GHz modules).
HV_FAMILY = {
    0x17: "XBee Series 1 (XB24-A, 802.15.4)",
    0x18: "XBee-PRO Series 1 (XBP24-A, 802.15.4)",
    0x19: "XBee Series 2 (XB24-B, Zigbee)",
    0x1A: "XBee-PRO Series 2 (XBP24-B, Zigbee)",
    0x1E: "XBee-PRO S2B (Zigbee)",
    0x21: "XBee-PRO S2C SMT",
    0x22: "XBee S2C SMT",
    0x2D: "XBee-PRO S2C TH",
    0x2E: "XBee S2C TH",
    0x30: "XBee-PRO SMT",
    0x41: "XBee 3 Micro/SMT",
    0x42: "XBee 3 TH",
}

# Hardware families that run only one firmware family (S2C, XBee 3 run either).
HV_ONLY_MODULE = {0x17: "xbee-802.15.4", 0x18: "xbee-802.15.4",
                  0x19: "xbee-zigbee", 0x1A: "xbee-zigbee", 0x1E: "xbee-zigbee"}

MM_TEXT = {0: "Digi mode (with ACKs)", 1: "802.15.4 no ACKs", 2: "802.15.4 with ACKs",
           3: "Digi mode, no ACKs"}
CE_TEXT = {0: "end device", 1: "coordinator"}


class SilentModuleError(RadioError):
    """No AT answer at all: wrong baud, not in API mode, or wrong API mode."""


def _int(data: bytes) -> int:
    return int.from_bytes(data, "big") if data else 0


def decode_setting(command: str, data: bytes) -> dict:
    """``{"raw": hex, "value": ..., "text": ...}`` for one AT answer."""
    raw = data.hex().upper()
    out: dict = {"raw": raw}
    n = _int(data)
    if command == "NI":
        text = data.decode("latin-1").rstrip("\x00").strip()
        out.update(value=text, text=repr(text) if text else "(empty)")
    elif command in ("SH", "SL"):
        out.update(value=f"{n:08X}", text=f"{n:08X}")
    elif command == "AP":
        out.update(value=n, text=AP_TEXT.get(n, f"unknown API mode {n}"))
    elif command == "BD":
        baud = BD_RATES[n] if n < len(BD_RATES) else n
        out.update(value=baud, text=f"{baud} baud (BD={n:X})")
    elif command == "CH":
        mhz = 2405 + 5 * (n - 11) if 11 <= n <= 26 else None
        out.update(value=n, text=f"0x{n:02X}" + (f" ({mhz} MHz)" if mhz else ""))
    elif command == "ID":
        out.update(value=raw, text=f"0x{n:0{max(4, 2 * len(data))}X}"
                   if len(data) <= 2 else f"0x{n:016X}")
    elif command in ("VR", "HV"):
        text = f"{n:04X}"
        if command == "HV":
            family = HV_FAMILY.get(n >> 8)
            text += f" ({family})" if family else " (unknown hardware family)"
        out.update(value=f"{n:04X}", text=text)
    elif command == "MY":
        out.update(value=n, text=f"0x{n:04X}" + (" (64-bit addressing)" if n >= 0xFFFE else ""))
    elif command == "MM":
        out.update(value=n, text=MM_TEXT.get(n, str(n)))
    elif command == "CE":
        out.update(value=n, text=CE_TEXT.get(n, str(n)))
    elif command == "NP":
        out.update(value=n, text=f"{n} bytes max payload")
    else:
        out.update(value=n, text=str(n))
    return out


def probe_module(link, timeout_s: float = 1.0) -> dict:
    """Settings of the module behind an :class:`XBeeSerialLink`, decoded.

    Returns ``{"port", "baud", "api_mode", "address64", "settings": {CMD: {...}},
    "missing": [...], "warnings": [...]}``.
    """
    settings: dict = {}
    missing: list = []
    first = True
    for cmd in REQUIRED + OPTIONAL:
        resp = link.at_command(cmd, timeout_s=timeout_s)
        if resp is None:
            if first:
                raise SilentModuleError(_silence_message(link, timeout_s))
            if cmd in REQUIRED:
                missing.append(cmd)
            continue
        first = False
        if not resp.ok:
            if cmd in REQUIRED:
                missing.append(cmd)
            continue
        settings[cmd] = decode_setting(cmd, resp.data)
    address = None
    if "SH" in settings and "SL" in settings:
        address = settings["SH"]["value"] + settings["SL"]["value"]
    warnings = []
    ap = settings.get("AP", {}).get("value")
    if ap is not None and ap != link.api_mode:
        warnings.append(f"module AP={ap} but the link uses API mode {link.api_mode}: "
                        f"use --api-mode {ap} (or set AP={link.api_mode})")
    bd = settings.get("BD", {}).get("value")
    if bd is not None and bd != link.baud:
        warnings.append(f"module BD says {bd} baud but it answered at {link.baud}")
    hv = settings.get("HV", {}).get("raw")
    only = HV_ONLY_MODULE.get(int(hv, 16) >> 8) if hv else None
    module = getattr(link, "module", None)
    if only is not None and module is not None and only != module:
        warnings.append(f"HV says {HV_FAMILY[int(hv, 16) >> 8]}, which runs {only} firmware, "
                        f"but --module is {module}: use --module {only}")
    my = settings.get("MY", {}).get("value")
    if my is not None and my < 0xFFFE:
        warnings.append(f"MY=0x{my:04X}: receivers get 0x81 frames with only this 16-bit "
                        f"source; set MY=FFFE to be named by the 64-bit address")
    if missing:
        warnings.append(f"no valid answer to {', '.join(missing)}")
    return {"port": link.port, "baud": link.baud, "api_mode": link.api_mode,
            "address64": address, "settings": settings, "missing": missing,
            "warnings": warnings}


def _silence_message(link, timeout_s) -> str:
    stats = link.decoder.stats
    heard = stats.garbage_bytes + stats.bad_checksum + stats.oversize + stats.truncated
    base = (f"serial port {link.port}: no AT response within {timeout_s:g} s at "
            f"{link.baud} baud, API mode {link.api_mode}")
    if heard:
        return (base + f"; bytes arrived but did not decode ({stats.garbage_bytes} garbage bytes, "
                f"{stats.bad_checksum} bad checksums): likely wrong --baud or wrong --api-mode")
    return (base + "; check --baud against the module's BD setting, that the module is in "
            "API mode (AP=1 or 2, not AP=0 transparent mode) and --api-mode matches AP")
