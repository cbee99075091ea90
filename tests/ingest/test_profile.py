"""Vehicle profile loading: the fixture loads; each malformed profile is a one-line ProfileError."""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import jsonschema
import pytest
import yaml

from pipeline.decode.plan import load_dbc
from pipeline.errors import ProfileError
from pipeline.profile.dbc import check_against_dbc
from pipeline.profile.load import load_profile, profile_from_dict
from pipeline.profile.schema import profile_json_schema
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


# --------------------------------------------------------------------------- schema v2


ROOT = Path(__file__).resolve().parents[2]
SUV_DBC = ROOT / "pipeline" / "synth" / "suv.dbc"
SUV_PROFILE = ROOT / "pipeline" / "synth" / "suv_profile.yaml"


def _contracts_example() -> dict:
    text = (ROOT / "docs" / "contracts.md").read_text()
    part = text[text.index("## Vehicle profile") :]
    found = re.search(r"```yaml\n(.*?)```", part, re.S)
    assert found is not None
    return yaml.safe_load(found.group(1))


def test_schema_file_is_current():
    # docs/profile.schema.json is what editors read: regenerate with pipeline.profile.dbc.write_json_schema
    on_disk = json.loads((ROOT / "docs" / "profile.schema.json").read_text())
    assert on_disk == json.loads(json.dumps(profile_json_schema()))


@pytest.mark.parametrize("source", ["contracts", "fixture", "suv"])
def test_profiles_valid_for_pydantic_and_the_json_schema(source):
    data = {
        "contracts": _contracts_example,
        "fixture": lambda: yaml.safe_load(PROFILE.read_text()),
        "suv": lambda: yaml.safe_load(SUV_PROFILE.read_text()),
    }[source]()
    jsonschema.validate(data, profile_json_schema())
    prof = profile_from_dict(data, f"{source}.yaml")
    if source != "fixture":
        check_against_dbc(prof, load_dbc(SUV_DBC))


def test_json_schema_rejects_what_pydantic_rejects(raw):
    schema = profile_json_schema()
    for bad in (_bad(raw, ("colour",), "red"), _bad(raw, ("channels", "vx", "max_age"), -1), _bad(raw, ("gap",), "long")):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, schema)


def test_v1_profile_is_v2_with_one_source(raw):
    prof = profile_from_dict(raw, "v1.yaml")
    assert list(prof.sources) == ["can"] and prof.sources["can"].kind == "can"
    assert all(ch.source == "can" and not ch.from_table for ch in prof.channels.values())
    assert prof.vehicle.steering_ratio == 15.0 and prof.steering_ratio == 15.0
    assert prof.features() == set() and prof.bus_of("SAS_Status") is None and not prof.transmitted_counts("SAS_Status")
    csv = {**raw, "csv": {"time": {"column": "t", "scale": 0.001}}}
    csv["channels"] = {k: {"columns": [f"c_{k}"], "max_age": 0.1} for k in raw["channels"]}
    p = profile_from_dict(csv, "csv.yaml")
    assert list(p.sources) == ["table"] and p.csv_time_column == "t" and p.csv_time_scale == 0.001
    assert p.channels["vx"].pairs() == (("table", "c_vx"),) and p.required_groups() == ["table"]


def test_contracts_example_resolves():
    prof = profile_from_dict(_contracts_example(), "ex.yaml")
    assert {n: s.kind for n, s in prof.sources.items()} == {"can": "can", "ins": "table"}
    assert prof.sources["ins"].clock_offset is None and prof.sources["ins"].align_with == "vx"
    assert prof.channels["x"].source == "ins" and prof.channels["vx"].source == "can"
    assert prof.channels["vx"].transform == "mean" and len(prof.channels["vx"].inputs) == 4
    assert prof.buses == {"powertrain": (0, "can0"), "radar": (1, "can1")}
    assert prof.bus_of("ESC_Dynamics") == "powertrain" and prof.bus_of("SAS_Status") == "powertrain"
    assert prof.messages["ESC_Dynamics"].checksum == "crc8_sae_j1850"
    assert prof.can_signals()["ESC_Dynamics"] == ("YawRate", "ESC_Checksum", "ESC_Counter")
    assert prof.features() == {"buses", "checksum", "counter", "several_sources", "clock_offset", "time_zone", "position_lever_arm"}
    assert prof.position_lever_arm == (-1.4, 0.3)
    assert prof.vehicle.wheelbase == pytest.approx(2.9) and prof.need("mass", "test") == 2100.0
    assert prof.required_groups()[:2] == ["ins", "ESC_WheelSpeeds"] or "ins" in prof.required_groups()


def _ex(mutate):
    data = _contracts_example()
    mutate(data)
    return data


@pytest.mark.parametrize(
    "mutate,needle",
    [
        (lambda d: d["vehicle"].update(mass=-1), "vehicle.mass: Input should be greater than 0"),
        (lambda d: d["vehicle"].update(steer_range=[1, -1]), "vehicle.steer_range: must be [low, high]"),
        (lambda d: d["vehicle"].update(colour=1), "vehicle.colour: unknown key (known: mass"),
        (lambda d: d.update(steering_ratio=12.0), "steering_ratio 12.0 and vehicle.steering_ratio 16.0 differ"),
        (lambda d: d.update(steer_is="road_wheel"), "steer_is: road_wheel with steering_ratio 16.0"),
        (lambda d: d.update(time_zone="Mars/Olympus"), "time_zone: 'Mars/Olympus' is not an IANA time zone"),
        (lambda d: d.update(default_bus="chassis"), "default_bus 'chassis' is not under buses:"),
        (lambda d: d["messages"]["ESC_Dynamics"].update(bus="body"), "messages.ESC_Dynamics.bus 'body' is not under buses:"),
        (lambda d: d["buses"].update(radar=[0]), "buses: channel 0 belongs to both powertrain and radar"),
        (lambda d: d["buses"].update(radar=-1), "buses.radar"),
        (lambda d: d["messages"]["ESC_Dynamics"]["checksum"].update(algorithm="crc32"), "checksum.algorithm: Input should be 'crc8_sae_j1850' or"),
        (lambda d: d["messages"]["ESC_Dynamics"].update(transmited=True), "messages.ESC_Dynamics.transmited: unknown key (known: bus, transmitted"),
        (lambda d: d.update(checksum={"algorithm": "crc8_sae_j1850"}), "checksum: is not a top-level key"),
        (lambda d: d["sources"]["ins"].update(kind="gnss"), "sources.ins: Input tag 'gnss'"),
        (lambda d: d["sources"]["ins"].pop("match"), "sources.ins: a table source of a drive with several sources needs match"),
        (lambda d: d["sources"]["ins"].pop("time"), "missing key sources.ins.time"),
        (lambda d: d["sources"]["ins"].pop("align"), "sources.ins: clock_offset: auto needs align"),
        (lambda d: d["sources"]["ins"].update(clock_offset=0.5), "sources.ins: align: is used with clock_offset: auto only"),
        (lambda d: d["sources"]["ins"]["align"].update({"with": "x"}), "channel x comes from this source itself"),
        (lambda d: d["sources"]["ins"]["align"].update({"with": "speed"}), "'speed' is not a channel"),
        (lambda d: d["sources"].update(gps={"kind": "table", "match": "*.gps", "time": {"column": "t"}}), "source(s) gps: no channel reads them"),
        (
            lambda d: d["sources"].update(gps={"kind": "table", "match": "*.gps", "time": {"column": "t"}}) or d["channels"]["vy"].pop("source"),
            "channel vy: several table sources (ins, gps)",
        ),
        (lambda d: d["channels"]["x"].update(source="gps"), "channel x: source 'gps' is not under sources:"),
        (lambda d: d["channels"]["x"].update(source="can"), "channel x: source can is a can source, so give signals"),
        (lambda d: d.update(csv={"time": {"column": "t"}}), "csv: is the v1 spelling of one table source"),
        (lambda d: d.pop("sources"), "channels read DBC signals and table columns: declare both sources"),
        (lambda d: d["channels"]["vx"].update(transform="weighted", params={"weights": [1, 2]}), "params.weights must be a list of 4 numbers"),
        (lambda d: d["channels"]["vx"].update(transform="weighted"), "transform weighted needs params.weights"),
        (
            lambda d: d["channels"]["steer"].update(transform="unwrap_deg", signals=["SAS_Status.SteeringWheelAngle", "ESC_Dynamics.YawRate"]),
            "takes 1 signal(s), 2 given",
        ),
        (
            lambda d: d["channels"].update(yaw={"transform": "sum", "signals": ["INS_Heading.Heading", "ESC_Dynamics.YawRate"]}),
            "yaw is unwrapped on its samples, so its signals must come from one message",
        ),
        (lambda d: d["channels"]["vx"].update(signals=[]), "channels.vx.signals: List should have at least 1 item"),
        (lambda d: d.update(transmitted="yes"), "transmitted: Input should be a valid boolean"),
    ],
)
def test_malformed_v2_profile(mutate, needle):
    with pytest.raises(ProfileError) as e:
        profile_from_dict(_ex(mutate), "v2.yaml")
    msg = str(e.value)
    assert msg.startswith("v2.yaml: ") and needle in msg and "\n" not in msg, msg


@pytest.mark.parametrize(
    "mutate,needle",
    [
        (lambda d: d["messages"].update(Nope={"bus": "radar"}), "messages.Nope: not a message of the DBC"),
        (lambda d: d["messages"]["ESC_Dynamics"]["checksum"].update(signal="ESC_Crc"), "signal 'ESC_Crc' is not in message ESC_Dynamics"),
        (lambda d: d["messages"]["ESC_Dynamics"]["checksum"].update(signal="YawRate"), "signal YawRate must be one whole byte"),
        (lambda d: d["messages"]["ESC_Dynamics"]["counter"].update(signal="YawRate"), "signal YawRate must be an unsigned integer"),
        (
            lambda d: (
                d.update(sources={"can": d["sources"]["can"], "ESC_Dynamics": d["sources"]["ins"]})
                or [c.update(source="ESC_Dynamics") for c in d["channels"].values() if "source" in c]
            ),
            "has the name of a DBC message",
        ),
    ],
)
def test_v2_profile_against_the_dbc(mutate, needle):
    prof = profile_from_dict(_ex(mutate), "v2.yaml")
    with pytest.raises(ProfileError) as e:
        check_against_dbc(prof, load_dbc(SUV_DBC))
    assert needle in str(e.value), str(e.value)


def test_a_consumer_refuses_what_it_does_not_implement(tmp_path):
    prof = profile_from_dict(_contracts_example(), "v2.yaml")
    with pytest.raises(ProfileError, match=r"^v2.yaml: uses .*buses.* which ingest does not implement yet"):
        prof.refuse_unsupported(set(), "ingest")
    prof.refuse_unsupported(set(prof.features()), "ingest")  # all implemented: no error


def test_vehicle_keys_a_consumer_needs(raw):
    prof = profile_from_dict(raw, "v1.yaml")
    with pytest.raises(ProfileError, match=r"v1.yaml: vehicle.mass missing \(the physics baseline needs it\)"):
        prof.need("mass", "the physics baseline")
    no_ratio = {k: v for k, v in raw.items() if k != "steering_ratio"}
    with pytest.raises(ProfileError, match="vehicle.steering_ratio missing"):
        _ = profile_from_dict(no_ratio, "v1.yaml").steering_ratio
    assert profile_from_dict({**no_ratio, "steer_is": "road_wheel"}, "v1.yaml").steering_ratio == 1.0


def test_align_with_an_inline_signal():
    def inline(d):
        d["channels"]["vx"] = {"source": "ins", "columns": ["speed_mps"]}
        d["sources"]["ins"]["align"]["with"] = {
            "signals": ["ESC_WheelSpeeds.WheelSpeedFL", "ESC_WheelSpeeds.WheelSpeedRR"],
            "transform": "mean",
            "scale": 0.25,
        }

    prof = profile_from_dict(_ex(inline), "v2.yaml")
    al = prof.sources["ins"].align_channel
    assert al is not None and al.source == "can" and al.transform == "mean" and al.scale == 0.25
    assert prof.can_signals()["ESC_WheelSpeeds"] == ("WheelSpeedFL", "WheelSpeedRR")  # decoded though no channel reads them
    check_against_dbc(prof, load_dbc(SUV_DBC))
    with pytest.raises(ProfileError, match="align.with.kind: unknown key"):
        profile_from_dict(_ex(lambda d: inline(d) or d["sources"]["ins"]["align"]["with"].update(kind="discrete")), "v2.yaml")
    with pytest.raises(ProfileError, match="comes from this source itself"):
        profile_from_dict(_ex(lambda d: d["sources"]["ins"]["align"].update({"with": {"columns": ["speed_mps"]}})), "v2.yaml")
