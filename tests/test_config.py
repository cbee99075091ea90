"""params.yaml and the configs: defaults in one place, every value checked with an error naming the key, a JSON Schema for editors."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jsonschema
import pytest
import yaml

from ddk.config import FrameOffsets, build
from pipeline.config import SECTIONS, params_json_schema, read_params, resolve_params, section_class
from pipeline.errors import ConfigError, InputError

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params.yaml"


def checked_sections() -> list[str]:
    """The sections whose config is a checked (pydantic) config."""
    return [s for s in SECTIONS if (c := section_class(s)) is not None and hasattr(c, "__pydantic_validator__")]


def shipped(section: str) -> dict:
    sec = dict(yaml.safe_load(PARAMS.read_text())[section] or {})
    if section == "train":
        sec.pop("variants", None)  # overrides, applied by `ddk train --variant`
    return sec


@pytest.mark.parametrize("section", checked_sections())
def test_defaults_equal_the_shipped_params(section: str) -> None:
    """One place for defaults: a config built from the shipped params.yaml equals the config's defaults."""
    cls = section_class(section)
    assert cls is not None
    assert build(cls, shipped(section), f"params.yaml: {section}") == cls()


def test_shipped_params_and_json_schema_agree() -> None:
    schema = params_json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(yaml.safe_load(PARAMS.read_text()), schema)
    bads: tuple[dict, ...] = ({"trian": {}}, {"evaluate": {"split": "tset"}}, {"evaluate": {"batch_size": 0}}, {"episodes": {"offsets": {"dx": -1}}})
    for bad in bads:
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, schema)


def test_schema_file_is_current() -> None:
    # docs/params.schema.json is what editors read: regenerate with `python -m pipeline.config docs/params.schema.json`
    on_disk = json.loads((ROOT / "docs" / "params.schema.json").read_text())
    assert on_disk == json.loads(json.dumps(params_json_schema()))


@pytest.mark.parametrize(
    "section, values, message",
    [
        ("evaluate", {"split": "tset"}, "evaluate.split: Input should be 'val' or 'test' (got 'tset')"),
        ("evaluate", {"batch_size": 0}, "evaluate.batch_size: Input should be greater than or equal to 1 (got 0)"),
        ("evaluate", {"batch_size": "8"}, "evaluate.batch_size: Input should be a valid integer (got '8')"),
        ("evaluate", {"plots": "yes"}, "evaluate.plots: Input should be a valid boolean (got 'yes')"),
        ("evaluate", {"horizons": [100, 100]}, "evaluate.horizons: distinct step counts >= 1 needed"),
        ("evaluate", {"bogus": 1}, "evaluate: unknown parameter(s) bogus"),
        ("episodes", {"offsets": {"dx": 2.0, "dy": 2.0, "dpsi_deg": 95}}, "episodes.offsets.dpsi_deg: Input should be less than 90 (got 95)"),
        ("episodes", {"offsets": {"dz": 1.0}}, "episodes.offsets.dz: unknown parameter"),
        ("episodes", {"pose_stride": 0}, "episodes.pose_stride: Input should be greater than or equal to 1 (got 0)"),
        ("episodes", {"window_steps": True}, "episodes.window_steps: Input should be a valid integer (got True)"),
    ],
)
def test_bad_values_name_file_and_key(section: str, values: dict, message: str) -> None:
    cls = section_class(section)
    assert cls is not None
    with pytest.raises(ConfigError) as info:
        build(cls, {**shipped(section), **values}, f"my.yaml: {section}")
    assert str(info.value).startswith("my.yaml: ") and message in str(info.value) and "\n" not in str(info.value)


def test_direct_construction_and_replace_are_checked_too() -> None:
    cls = section_class("evaluate")
    assert cls is not None
    with pytest.raises(ConfigError, match="evaluate.batch_size"):
        cls(batch_size=-1)
    with pytest.raises(ConfigError, match="evaluate.split"):
        dataclasses.replace(cls(), split="train")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cls().split = "val"


def test_one_spelling_of_the_frame_offsets() -> None:
    """episodes, train and baselines.edmdc all spell the offsets {dx, dy, dpsi_deg} (ddk.config.FrameOffsets)."""
    params = yaml.safe_load(PARAMS.read_text())
    for where in (params["episodes"], params["train"], params["baselines"]["edmdc"]):
        assert FrameOffsets(**where["offsets"]) == FrameOffsets()
        assert not {"dx", "dy", "dpsi_deg", "dpsi"} & set(where)


def test_the_params_rule(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert resolve_params(None) is None  # no ./params.yaml: the built-in defaults
    with pytest.raises(InputError, match="params file not found"):
        resolve_params(tmp_path / "missing.yaml")
    (tmp_path / "params.yaml").write_text("evaluate: {}\n")
    assert resolve_params(None) == Path("params.yaml")
    (tmp_path / "typo.yaml").write_text("evalaute: {}\n")
    with pytest.raises(ConfigError, match="unknown section.*evalaute"):
        read_params(tmp_path / "typo.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n")
    with pytest.raises(InputError, match="mapping of sections"):
        read_params(tmp_path / "list.yaml")
    (tmp_path / "bad.yaml").write_text("a: [\n")
    with pytest.raises(InputError, match="not valid YAML"):
        read_params(tmp_path / "bad.yaml")
    from pipeline.plan import check_file

    with pytest.raises(InputError, match="not valid YAML"):  # the pipeline: check reads the file as the stages do, not silently
        check_file(tmp_path / "bad.yaml")
    assert check_file(tmp_path / "params.yaml") is None  # no pipeline: section (a command run on its own)


def test_one_error_base_and_configs_raise_config_errors() -> None:
    """Every error class of ddk/ and pipeline/ that reaches a user is a DdkError (the one base the CLI catches), and a
    config's own check raises ConfigError, never a bare ValueError for someone to convert."""
    import importlib
    import inspect
    import pkgutil

    import ddk
    import pipeline
    from ddk.baselines.edmdc import EdmdcConfig
    from ddk.baselines.physics import PhysicsConfig
    from ddk.bicycle import BicycleParams
    from ddk.errors import DdkError
    from pipeline.baselines import WindowConfig

    internal = {
        "_Handover",
        "TimeBaseError",
        "BusConflict",
        "StuckClock",
        "Unidentifiable",
        "NotFitted",  # pipeline.episodes.biases: the log keeps its values, the reason in the episodes report
    }  # caught inside pipeline/ and reported as an InputError (by name: modules move)
    found = []
    for pkg in (ddk, pipeline):
        for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if info.name.endswith("__main__"):
                continue
            mod = importlib.import_module(info.name)
            for name, obj in vars(mod).items():
                if inspect.isclass(obj) and issubclass(obj, BaseException) and obj.__module__ == info.name:
                    found.append(f"{info.name}.{name}")
                    assert issubclass(obj, DdkError) or name in internal, f"{info.name}.{name} is no DdkError"
    assert "ddk.bicycle.BicycleParamsError" in found and {"ddk.mpc.MpcConfigError", "ddk.mpc_problem.MpcConfigError"} & set(found)
    for make in (
        lambda: EdmdcConfig(lift="spline"),
        lambda: PhysicsConfig(lf=1.0),
        lambda: WindowConfig(window_steps=0),
        lambda: BicycleParams(mass=-1.0, iz=1.0, lf=1.0, lr=1.0, cf=1.0, cr=1.0, steering_ratio=16.0, a_throttle=1.0, a_brake=1.0, drag=0.0),
    ):
        with pytest.raises(ConfigError):
            make()
    with pytest.raises(TypeError, match="not a @config class"):
        build(WindowConfig, {}, "params.yaml: baselines.edmdc")


def test_the_schema_offers_no_key_the_stage_refuses() -> None:
    """Oracle: the stage's own validator. Every key the schema offers under track.mpc is one TrackConfig takes; the
    keys it refuses (N_p, N_c: set by track.horizons) are refused by the schema too, so an editor never suggests them."""
    from pipeline.track.controllers import TRACK_MPC, TrackConfig

    schema = params_json_schema()
    mpc = schema["$defs"][schema["properties"]["track"]["properties"]["mpc"]["$ref"].rsplit("/", 1)[1]]
    for key in mpc["properties"]:
        value = getattr(TRACK_MPC, key)
        build(TrackConfig, {"mpc": {key: list(value) if isinstance(value, tuple) else value}}, "params.yaml: track")
    for key in ("n_p", "n_c"):
        with pytest.raises(ConfigError, match=f"{key} is set by track.horizons"):
            build(TrackConfig, {"mpc": {key: 30}}, "params.yaml: track")
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate({"track": {"mpc": {key: 30}}}, schema)
