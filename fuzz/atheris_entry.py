"""Child process of ``python -m fuzz --atheris TARGET``: one target under atheris (libFuzzer)."""

import sys

import atheris

# the decoders, imported here so that atheris instruments them for coverage (the targets
# import them lazily, which would be too late)
with atheris.instrument_imports():
    import drivers.bus.messages  # noqa: F401
    import drivers.mavlink.link  # noqa: F401
    import drivers.natnet.client  # noqa: F401
    import drivers.natnet.frame  # noqa: F401
    import drivers.natnet.messages  # noqa: F401
    import drivers.natnet.modeldef  # noqa: F401
    import drivers.natnet.wire  # noqa: F401
    import drivers.xbee.decoder  # noqa: F401
    import drivers.xbee.frames  # noqa: F401
    import ground_station.mission.fields  # noqa: F401
    import ground_station.mission.loader  # noqa: F401
    import ground_station.mission.yamltree  # noqa: F401
from fuzz.targets import TARGETS  # noqa: E402


def main():
    name = sys.argv.pop(1)
    check = TARGETS[name][1]
    atheris.Setup(sys.argv, check)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
