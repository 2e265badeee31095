"""argparse value types shared by the command lines (flotilla sub-commands and the drivers' own
``python -m drivers.X`` tools), here so the drivers need nothing from the ground station."""

import argparse


def positive(kind):
    """An argparse type: ``kind(text)`` (int or float) that must be > 0."""
    noun = {"int": "an integer", "float": "a number"}.get(kind.__name__, f"a {kind.__name__}")

    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {noun}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
        return value

    parse.__name__ = f"positive {kind.__name__}"
    return parse


def port(text):
    """An argparse type: a TCP/UDP port number 1..65535."""
    value = positive(int)(text)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port (1..65535)")
    return value
