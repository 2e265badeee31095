"""Typed readers for :class:`~.yamltree.Node` values; each raises MissionError.

Bools are never numbers, floats are never counts, NaN and infinity are never
accepted, and an unknown key is reported with the closest known key.
"""

import difflib
import math
import re

_KIND_WORDS = {"map": "a mapping", "seq": "a list", "scalar": "a single value"}


def describe(node):
    """Short description of what a node holds, for 'got ...' messages."""
    if node.kind != "scalar":
        return _KIND_WORDS[node.kind]
    v = node.value
    if v is None:
        return "nothing (null)"
    if isinstance(v, bool):
        return f"a boolean ({str(v).lower()})"
    if isinstance(v, (int, float)):
        return f"the number {v!r}"
    if isinstance(v, str):
        return f"the text {v!r}"
    return f"{type(v).__name__} {v!r}"


def suggestion(word, options):
    """' (did you mean 'x'?)' for the closest option, else ''."""
    close = difflib.get_close_matches(str(word), [str(o) for o in options], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def mapping(node, known, required=(), what="a mapping"):
    """The ``dict[str, Node]`` of a mapping with only ``known`` keys and all ``required``."""
    if node.kind != "map":
        raise node.error(f"must be {what}, got {describe(node)}")
    for key, child in node.value.items():
        if key not in known:
            hint = suggestion(key, known) or "; known keys: " + ", ".join(known)
            raise child.error(f"unknown key {key!r}{hint}", at_key=True)
    for key in required:
        if key not in node.value:
            raise node.child_error(key, "missing (required)")
    return node.value


def keyed(node, what):
    """The ``dict[str, Node]`` of a mapping whose keys are data (task names, "a->b")."""
    if node.kind != "map":
        raise node.error(f"must be {what}, got {describe(node)}")
    return node.value


def sequence(node, length=None, min_len=0, what="a list"):
    """The ``list[Node]`` of a sequence, optionally of a fixed length."""
    if node.kind != "seq":
        raise node.error(f"must be {what}, got {describe(node)}")
    n = len(node.value)
    if length is not None and n != length:
        raise node.error(f"must have {length} entries, got {n}")
    if n < min_len:
        raise node.error(f"must have at least {min_len} entr{'y' if min_len == 1 else 'ies'}, got {n}")
    return node.value


# No quantity in a mission comes near this (a gain of 1e9 1/s, 1e9 m, 32 years): beyond
# it the linear algebra of the design and the moments overflows instead of failing clearly.
MAX_MAGNITUDE = 1e9


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def number(node, lo=None, hi=None, lo_open=False, unit=""):
    """A finite real number in ``[lo, hi]`` (``(lo, hi]`` when ``lo_open``)."""
    v = node.value if node.kind == "scalar" else None
    u = f" {unit}" if unit else ""
    if node.kind != "scalar" or not _is_number(v):
        raise node.error(f"must be a number{u}, got {describe(node)}")
    try:
        v = float(v)
    except OverflowError:
        raise node.error(f"must be at most {MAX_MAGNITUDE:g} in magnitude{u}, got an integer "
                         f"of {len(str(node.value))} digits") from None
    if not math.isfinite(v):
        raise node.error(f"must be a finite number{u}, got {node.value!r}")
    if abs(v) > MAX_MAGNITUDE:
        raise node.error(f"must be at most {MAX_MAGNITUDE:g} in magnitude{u}, got {v:g}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        bound = f"> {lo:g}" if lo_open else f">= {lo:g}"
        raise node.error(f"must be {bound}{u}, got {v:g}")
    if hi is not None and v > hi:
        raise node.error(f"must be <= {hi:g}{u}, got {v:g}")
    return v


def integer(node, lo=None, hi=None, what="an integer"):
    """A whole number (YAML int, not a float or bool) in ``[lo, hi]``."""
    v = node.value if node.kind == "scalar" else None
    if node.kind != "scalar" or not isinstance(v, int) or isinstance(v, bool):
        raise node.error(f"must be {what}, got {describe(node)}")
    if lo is not None and v < lo:
        raise node.error(f"must be >= {lo}, got {v}" if hi is None else f"must be in {lo}..{hi}, got {v}")
    if hi is not None and v > hi:
        raise node.error(f"must be in {lo}..{hi}, got {v}" if lo is not None else f"must be <= {hi}, got {v}")
    return v


def string(node, pattern=None, pattern_text=None, choices=None):
    """A text value, optionally matching ``pattern`` (full match) or one of ``choices``."""
    v = node.value if node.kind == "scalar" else None
    if node.kind != "scalar" or not isinstance(v, str):
        want = "one of " + ", ".join(choices) if choices else "text"
        raise node.error(f"must be {want}, got {describe(node)}")
    if choices is not None and v not in choices:
        raise node.error(f"must be one of {', '.join(choices)}, got {v!r}{suggestion(v, choices)}")
    if pattern is not None and not re.fullmatch(pattern, v):
        raise node.error(f"must be {pattern_text or 'matching ' + pattern}, got {v!r}")
    return v


def boolean(node):
    v = node.value if node.kind == "scalar" else None
    if node.kind != "scalar" or not isinstance(v, bool):
        raise node.error(f"must be true or false, got {describe(node)}")
    return v
