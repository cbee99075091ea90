"""Vehicle profile loading: the fixture loads; each malformed profile is a one-line ProfileError."""

from __future__ import annotations

import copy

import pytest
import yaml

from pipeline.decode import load_dbc
from pipeline.errors import ProfileError
from pipeline.profile import check_against_dbc, load_profile
from tests.helpers.drive import DBC, PROFILE


@pytest.fixture()
def raw():
    return yaml.safe_load(PROFILE.read_text())


def _write(tmp_path, data):
    p = tmp_path / "p.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_fixture_profile_loads_and_matches_dbc():
    prof = load_profile(PROFILE)
    assert prof.output_channels == ("x", "y", "yaw", "vx", "vy", "yaw_rate", "steer", "pedal")
    assert prof.channels["pedal"].params == {"throttle_full": 100.0, "brake_full": 100.0}
    assert prof.channels["yaw_rate"].scale == pytest.approx(0.017453292519943295)
    check_against_dbc(prof, load_dbc(DBC))
    assert prof.can_signals()["INS_Position"] == ("Latitude", "Longitude")


def _bad(raw, path, value):
    data = copy.deepcopy(raw)
    cur = data
    for k in path[:-1]:
        cur = cur[k]
    if value is None:
        del cur[path[-1]]
    else:
        cur[path[-1]] = value
    return data


@pytest.mark.parametrize(
    "path,value,needle",
    [
        (("channels", "vx"), None, "vx missing"),
        (("longitudinal",), "torque", "longitudinal"),
        (("channels", "vx", "transform"), "nope", "unknown transform"),
        (("channels", "x", "signals"), ["INS_Position.Latitude"], "takes 2 signal"),
        (("channels", "vx", "max_age"), -1, "max_age"),
        (("channels", "vx", "kind"), "smooth", "kind"),
        (("channels", "vx", "signals"), ["VelForward"], "Message.Signal"),
        (("channels", "pedal", "params"), {"full": 1.0}, "no param"),
        (("gap",), "long", "gap"),
        (("reference",), {"lat": 123.0, "lon": 0.0}, "latitude"),
        (("colour",), "red", "unknown key"),
        (("channels", "yaw", "signals"), ["INS_Heading.Heading", "X.Y"], "takes 1 signal"),
    ],
)
def test_malformed_profile(tmp_path, raw, path, value, needle):
    p = _write(tmp_path, _bad(raw, path, value))
    with pytest.raises(ProfileError) as e:
        load_profile(p)
    msg = str(e.value)
    assert msg.startswith(str(p)) and needle in msg and "\n" not in msg


@pytest.mark.parametrize(
    "signal,needle", [("INS_Velocity.VelFwd", "signal 'INS_Velocity.VelFwd' is not in the DBC"), ("Nope.VelForward", "message 'Nope'")]
)
def test_profile_naming_signal_dbc_lacks(tmp_path, raw, signal, needle):
    p = _write(tmp_path, _bad(raw, ("channels", "vx", "signals"), [signal]))
    with pytest.raises(ProfileError) as e:
        check_against_dbc(load_profile(p), load_dbc(DBC))
    assert "channel vx" in str(e.value) and needle in str(e.value) and str(p) in str(e.value)


def test_not_yaml_and_missing(tmp_path):
    p = tmp_path / "p.yaml"
    p.write_text("name: [unclosed\n")
    with pytest.raises(ProfileError, match="not valid YAML"):
        load_profile(p)
    with pytest.raises(ProfileError, match="not found"):
        load_profile(tmp_path / "none.yaml")
