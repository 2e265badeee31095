"""Bus configuration from a mission's bus section, and key-expression names."""

import json
from types import SimpleNamespace

import pytest
import zenoh

from drivers.bus import keys
from drivers.bus.config import DEFAULT_LISTEN, BusConfig, bus_config_from_mission
from drivers.bus.errors import BusConfigError, BusNameError
from ground_station.errors import MissionError


def zget(conf, key):
    return json.loads(conf.get_json(key))


def test_defaults_are_loopback_peer_without_multicast():
    for section in (None, {}, {"mode": "peer", "listen": ["tcp/127.0.0.1:7447"], "connect": []}):
        cfg = BusConfig.from_section(section)
        assert cfg == BusConfig("peer", DEFAULT_LISTEN, ())
        z = cfg.to_zenoh()
        assert zget(z, "mode") == "peer"
        assert zget(z, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
        assert zget(z, "connect/endpoints") == []
        assert zget(z, "scouting/multicast/enabled") is False
        assert zget(z, "scouting/gossip/enabled") is None  # zenoh's default: on


def test_router_client_mode():
    cfg = BusConfig.from_section({"mode": "client", "connect": ["tcp/10.0.0.2:7447", "tcp/10.0.0.3:7447"]})
    assert cfg.mode == "client" and cfg.listen == ()
    z = cfg.to_zenoh()
    assert zget(z, "mode") == "client"
    assert zget(z, "connect/endpoints") == ["tcp/10.0.0.2:7447", "tcp/10.0.0.3:7447"]
    assert zget(z, "listen/endpoints") == []
    assert zget(z, "scouting/multicast/enabled") is False


def test_client_mode_accepts_the_loaders_default_listen():
    cfg = BusConfig.from_section({"mode": "client", "listen": list(DEFAULT_LISTEN),
                                  "connect": ["tcp/router.lab:7447"]})
    assert cfg.listen == ()


def test_multi_host_peer():
    cfg = BusConfig.from_section({"listen": ["tcp/0.0.0.0:7447", "udp/[::1]:7448"],
                                  "connect": ["tcp/192.168.1.10:7447#iface=eth0"]})
    assert zget(cfg.to_zenoh(), "listen/endpoints") == ["tcp/0.0.0.0:7447", "udp/[::1]:7448"]
    assert zget(cfg.to_zenoh(), "connect/endpoints") == ["tcp/192.168.1.10:7447#iface=eth0"]


@pytest.mark.parametrize("section, field, words", [
    ({"mode": "router"}, "bus.mode", "not one of peer, client"),
    ({"mode": "client"}, "bus.connect", "at least one router"),
    ({"mode": "client", "listen": ["tcp/0.0.0.0:1"], "connect": ["tcp/a:1"]}, "bus.listen", "does not listen"),
    ({"listen": "tcp/127.0.0.1:7447"}, "bus.listen", "list of endpoints"),
    ({"listen": [7447]}, "bus.listen[0]", "not an endpoint"),
    ({"listen": ["127.0.0.1:7447"]}, "bus.listen[0]", "PROTOCOL/ADDRESS"),
    ({"listen": ["foo/127.0.0.1:7447"]}, "bus.listen[0]", "not supported"),
    ({"listen": ["tcp127.0.0.1"]}, "bus.listen[0]", "PROTOCOL/ADDRESS"),
    ({"connect": ["tls/host:7447"]}, "bus.connect[0]", "not supported"),
    ({"connect": ["tcp/host:99999"]}, "bus.connect[0]", "PORT 0..65535"),
    ({"connect": ["tcp/host"]}, "bus.connect[0]", "HOST:PORT"),
    ({"connect": ["tcp/h:1", "tcp/h:1"]}, "bus.connect[1]", "twice"),
    ({"listen": [], "connect": []}, "bus", "reach nobody"),
    ({"routers": []}, "bus.routers", "unknown field"),
    ([1, 2], "bus", "mapping"),
])
def test_bad_sections_name_the_field(section, field, words):
    with pytest.raises(BusConfigError, match=words) as info:
        BusConfig.from_section(section)
    assert info.value.field == field
    assert str(info.value).startswith(field + ": ")
    assert "\n" not in str(info.value)


def test_zenoh_parse_errors_are_one_clean_line():
    # Passes our syntax check, zenoh's endpoint parser refuses it.
    with pytest.raises(BusConfigError) as info:
        BusConfig.from_section({"connect": ["tcp/h:1#"]})
    assert info.value.field == "bus.connect"
    assert "Endpoints must be of the form" in str(info.value)
    assert ".rs:" not in str(info.value) and "\n" not in str(info.value)


def test_mission_errors_name_the_file():
    mission = SimpleNamespace(source="m.yaml", bus={"mode": "client", "connect": []})
    with pytest.raises(MissionError) as info:
        bus_config_from_mission(mission)
    assert str(info.value).startswith("m.yaml:0: bus.connect: ")
    ok = SimpleNamespace(source="m.yaml", bus={"mode": "peer", "listen": ["tcp/127.0.0.1:7000"],
                                               "connect": []})
    assert bus_config_from_mission(ok).listen == ("tcp/127.0.0.1:7000",)


def test_bus_for_mission():
    from drivers.bus import Bus
    mission = SimpleNamespace(source="m.yaml", site="mcoste_tank",
                              bus={"mode": "peer", "listen": ["tcp/127.0.0.1:7447"], "connect": []})
    bus = Bus.for_mission(mission)
    assert bus.site == "mcoste_tank" and bus.config == BusConfig()
    with pytest.raises(MissionError, match="m.yaml:0: site: .*not a valid bus key chunk"):
        Bus.for_mission(SimpleNamespace(source="m.yaml", site="a/b", bus={}))


def test_with_endpoints_revalidates():
    cfg = BusConfig().with_endpoints(listen=[], connect=["tcp/127.0.0.1:9"])
    assert cfg.listen == () and cfg.connect == ("tcp/127.0.0.1:9",)
    with pytest.raises(BusConfigError):
        BusConfig().with_endpoints(listen=[], connect=[])


def test_to_zenoh_gives_a_fresh_config_each_time():
    cfg = BusConfig()
    assert isinstance(cfg.to_zenoh(), zenoh.Config)
    assert cfg.to_zenoh() is not cfg.to_zenoh()


def test_keys():
    assert keys.mocap("tank") == "flotilla/tank/mocap"
    assert keys.state("tank") == "flotilla/tank/state"
    assert keys.cmd("tank", "boat1") == "flotilla/tank/cmd/boat1"
    assert keys.telemetry("tank", "boat-2") == "flotilla/tank/telemetry/boat-2"
    assert keys.alive("tank", "radio") == "flotilla/tank/alive/radio"
    assert keys.cmd_all("tank") == "flotilla/tank/cmd/*"
    for k in (keys.telemetry_all("tank"), keys.cmd("mcoste_tank", "b1"), keys.alive_all("x")):
        zenoh.KeyExpr(k)  # valid key expressions for zenoh itself
    assert zenoh.KeyExpr(keys.telemetry_all("tank")).includes(keys.telemetry("tank", "b7"))
    assert keys.boat_of("flotilla/tank/telemetry/b7") == "b7"
    assert keys.boat_of("flotilla/tank/cmd/b7") == "b7"
    assert keys.boat_of("flotilla/tank/mocap") is None
    assert keys.boat_of("other/tank/cmd/b7") is None


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "a*", "$x", "a?b", "a#b", "a b", "ä", "x" * 65, None, 3])
def test_bad_names_are_refused(bad):
    with pytest.raises(BusNameError, match="not a valid bus key chunk"):
        keys.cmd("tank", bad)
    with pytest.raises(BusNameError, match="site"):
        keys.mocap(bad)
