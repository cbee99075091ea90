"""Each dataset kind through the real `dvc repro`, in a fresh git repo each: the pipeline follows the data.

- a CSV folder with one log (split by time inside it), a car that is not the synthetic SUV;
- the README's "Your own car": two CSV logs, pinned splits (train on one, test on the other),
  its shell commands run as written (only the training budget shrunk, as for every CI run);
- CAN logs of a car the pipeline does not know (the SUV's recording, moved out of data/synth:
  to the pipeline it is a user's car, tracked against its identified plant).
The synthetic default is tests/test_dvc_pipeline.py.

Oracles: the stages DVC ran (dvc.lock) are exactly those the data call for; the track stage
drove the identified plant, never the SUV; the report lists what ran and what did not.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from pipeline.artifacts.synth import read_synth
from tests.helpers.dvc_budget import CI_BUDGET, merge

ROOT = Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.slow

SMALL = CI_BUDGET  # the smallest training and tracking that still exercise every stage


def _env() -> dict:
    return {**os.environ, "DVC_NO_ANALYTICS": "1", "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}


def _run(args: list[str] | str, cwd: Path, env: dict | None = None) -> str:
    proc = subprocess.run(args, cwd=cwd, env=env or _env(), capture_output=True, text=True, timeout=1800, shell=isinstance(args, str))
    cmd = args if isinstance(args, str) else " ".join(args)
    assert proc.returncode == 0, f"{cmd} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout + proc.stderr


def _fresh_repo(work: Path) -> Path:
    for item in ("pipeline", "ddk", "dvc.yaml", "params.yaml", ".dvcignore", ".dvc/config", ".dvc/.gitignore"):
        src, dst = ROOT / item, work / item
        if src.is_dir():
            shutil.copytree(src, dst, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
        else:
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)
    _run(["git", "init", "-q"], work)
    return work


def _commit(work: Path) -> None:
    _run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "add", "-A"], work)
    _run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "data"], work)


def _shrink(work: Path) -> None:
    params = yaml.safe_load((work / "params.yaml").read_text())
    (work / "params.yaml").write_text(yaml.safe_dump(merge(params, SMALL), sort_keys=False))


def _stages(work: Path) -> set[str]:
    return set(yaml.safe_load((work / "dvc.lock").read_text())["stages"])


def _assert_identified(work: Path) -> None:
    track = json.loads((work / "results/evaluate/track/metrics.json").read_text())
    assert track["plant"]["kind"] == "identified" and track["plant"]["name"].startswith("identified plant")
    assert track["table_ix"] and {r["controller"] for r in track["table_ix"]} <= set(track["runs"])
    report = (work / "results/report/report.md").read_text()
    assert "Closed-loop P2P tracking on the identified plant" in report and "The plant is the **identified plant" in report


def readme_commands() -> list[str]:
    """The shell lines of the README's "Your own car" worked example (the ```sh blocks of that section)."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Your own car", 1)[1].split("\n## ", 1)[0]
    lines = []
    for block in re.findall(r"```sh\n(.*?)```", section, flags=re.S):
        for line in block.splitlines():
            line = line.split(" #", 1)[0].strip()
            if line:
                lines.append(line)
    return lines


def test_readme_your_own_car_two_csv_logs_pinned(tmp_path: Path) -> None:
    work = _fresh_repo(tmp_path / "repo")
    cmds = readme_commands()
    assert any(c.startswith("ddk profile init --csv") for c in cmds) and cmds[-1] == "dvc repro"
    for cmd in cmds[:-1]:
        _run(cmd, work)
    _shrink(work)  # the one departure from the README: CI's training budget
    _commit(work)
    _run(shlex.split(cmds[-1]), work)
    stages = _stages(work)
    assert {"ingest_csv@csv", "episodes", "evaluate", "track@identified", "report"} <= stages
    assert not {s for s in stages if s.startswith(("synth", "replay", "ingest@"))}
    ep = json.loads((work / "data/episodes/report.json").read_text())
    assert ep["split"]["by"] == "pinned"
    assert ep["splits"]["test"]["logs"] == ["lap_b"] and ep["splits"]["train"]["logs"] == ["lap_a"]
    assert ep["dropped_samples"]["standstill"] > 0  # --min-speed trimmed the stops
    _assert_identified(work)
    physics = json.loads((work / "models/physics/config.json").read_text())
    assert physics["config"]["steering_ratio"] == 1.0 and physics["config"]["lf"] == pytest.approx(1.02)
    report = (work / "results/report/report.md").read_text()
    assert "## Stages: what ran and why" in report and "CSV logs carry no CAN frames to replay" in report


def test_csv_folder_with_one_log(tmp_path: Path) -> None:
    work = _fresh_repo(tmp_path / "repo")
    _run(["ddk", "demo-car", "--out", "mycar", "--log", "only", "--duration", "300"], work)
    _run(
        "ddk profile init --csv mycar/only.csv --vehicle mass=1350 --vehicle lf=1.02 --vehicle lr=1.58 "
        "--vehicle steer_range=0.6 --out mycar/profile.yaml",
        work,
    )
    _run("sed -i 's/brake_full: [0-9.]*/brake_full: 9000.0/' mycar/profile.yaml", work)
    _run(["ddk", "init", "--logs", "mycar", "--profile", "mycar/profile.yaml", "--split", "time", "--block-s", "60"], work)
    params = yaml.safe_load((work / "params.yaml").read_text())
    assert params["ingest"]["dbc"] is None and params["pipeline"] == {"synth": [], "can": [], "csv": ["csv"], "track": ["identified"]}
    _shrink(work)
    _commit(work)
    _run(["dvc", "repro"], work)
    stages = _stages(work)
    assert {"ingest_csv@csv", "track@identified", "report"} <= stages
    assert not {s for s in stages if s.startswith(("synth", "replay", "ingest@"))}
    ep = json.loads((work / "data/episodes/report.json").read_text())
    assert ep["split"]["by"] == "time" and all(ep["splits"][s]["logs"] == ["only"] for s in ("train", "val", "test"))
    _assert_identified(work)
    # nothing runs twice
    assert "Running stage" not in _run(["dvc", "repro"], work)


def test_can_logs_of_a_car_the_pipeline_does_not_know(tmp_path: Path) -> None:
    work = _fresh_repo(tmp_path / "repo")
    (work / "synth.yaml").write_text(yaml.safe_dump({"synth": {"recording": "clean", "episodes": 4, "duration_s": 40, "workers": 1}}))
    _run(["ddk", "synth", "--params", "synth.yaml", "--out", "car"], work)  # outside data/synth: a user's recording
    profile = yaml.safe_load((work / "car/suv_profile.yaml").read_text())
    profile.setdefault("vehicle", {}).update(
        {"mass": 2100.0, "lf": 1.35, "lr": 1.55, "steer_range": [-8.32, 8.32], "longitudinal_range": [-1.0, 1.0]}
    )
    (work / "car/suv_profile.yaml").write_text(yaml.safe_dump(profile, sort_keys=False))
    (work / "synth.yaml").unlink()
    _run(["ddk", "init", "--logs", "car/logs", "--dbc", "car/suv.dbc", "--profile", "car/suv_profile.yaml"], work)
    params = yaml.safe_load((work / "params.yaml").read_text())
    assert params["pipeline"] == {"synth": [], "can": ["can"], "csv": [], "track": ["identified"]}
    _shrink(work)
    _commit(work)
    _run(["dvc", "repro"], work)
    stages = _stages(work)
    assert {"ingest@can", "replay@can", "track@identified", "report"} <= stages
    assert not {s for s in stages if s.startswith(("synth", "ingest_csv"))}
    assert json.loads((work / "results/evaluate/replay/summary.json").read_text())
    _assert_identified(work)


def test_a_pipeline_section_that_contradicts_the_data_is_one_line(tmp_path: Path) -> None:
    # The plan is checked where DVC runs the stage (DVC_STAGE set); the same command typed by hand runs
    # (tests/cli/test_by_hand.py).
    work = _fresh_repo(tmp_path / "repo")
    _run(["ddk", "demo-car", "--out", "mycar", "--log", "only", "--duration", "30"], work)
    _run("ddk profile init --csv mycar/only.csv --out mycar/profile.yaml", work)
    (work / "mycar/car.dbc").write_text("")  # ingest@can's dependency (the plan's check comes before the DBC is read)
    params = yaml.safe_load((work / "params.yaml").read_text())
    params["ingest"].update({"logs": "mycar", "dbc": "mycar/car.dbc", "profile": "mycar/profile.yaml"})  # the user forgot the pipeline section
    params["pipeline"]["synth"] = []
    (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    _commit(work)
    proc = subprocess.run(["dvc", "repro", "ingest@can"], cwd=work, env=_env(), capture_output=True, text=True)
    assert proc.returncode != 0
    err = proc.stdout + proc.stderr
    assert "error: params.yaml: ingest.logs are CSV tables but pipeline.can is [can]" in err and "ddk init" in err
    assert not (work / "data/ingested").exists()


def test_default_pipeline_on_the_production_recording(tmp_path: Path) -> None:
    # The default pipeline with the params change that puts it on the production recording (h/drive, issue 9):
    # two buses, tx frames, checksums, a boot clock, and the INS as a CSV per drive folder on its own clock.
    work = _fresh_repo(tmp_path / "repo")
    params = yaml.safe_load((work / "params.yaml").read_text())
    prod = {
        "synth": {"recording": "production", "episodes": 4, "duration_s": 40, "workers": 1},
        "ingest": {"dbc": "data/synth/suv_production.dbc", "profile": "data/synth/suv_production_profile.yaml", "workers": 1},
    }
    (work / "params.yaml").write_text(yaml.safe_dump(merge(merge(params, prod), SMALL), sort_keys=False))
    _commit(work)
    _run(["dvc", "repro"], work)
    assert {"synth@suv", "ingest@can", "replay@can", "track@suv", "report"} <= _stages(work)
    report = json.loads((work / "data/ingested/report.json").read_text())
    recording = read_synth(work / "data/synth").recording
    assert [r["drive"] for r in report["logs"]] == [e.name for e in recording.episodes]
    for r, ep in zip(report["logs"], recording.episodes):
        ins = r["sources"]["ins"]
        assert ep.ins_clock_offset_s is not None
        assert ins["method"] == "estimated" and abs(ins["offset_s"] - ep.ins_clock_offset_s) < 0.002, (r["drive"], ins)
        assert {k: {x: n for x, n in v.items() if n} for k, v in r["rejected_by_message"].items()} == ep.rejects
    replay = json.loads((work / "results/evaluate/replay/summary.json").read_text())
    assert replay["frames"]["received"] == replay["frames"]["read"] > 0 and replay["windows"]["scored"] > 0
    assert "didn't change, skipping" in _run(["dvc", "repro"], work)


def test_readme_your_own_car_with_a_poor_physics_fit_and_a_short_model_list(tmp_path: Path) -> None:
    # Issue 19: the README's flow as written, on data whose physics fit is poor (the profile's lf, lr swapped, the
    # centre of gravity on the wrong axle: plain least squares gave Cr/m = -237 on these logs) and with the model
    # list cut to one Koopman model and two baselines (once a missing-dependency failure). Oracles: dvc.lock (what
    # ran), the physics model's own parameters (a car: every stiffness group >= 0), the track folder and report.
    work = _fresh_repo(tmp_path / "repo")
    cmds = readme_commands()
    for cmd in cmds[:-1]:
        cmd = cmd.replace("ddk demo-car --out mycar", "ddk demo-car --out mycar --duration 120")
        cmd = cmd.replace("--vehicle lf=1.02 --vehicle lr=1.58", "--vehicle lf=1.58 --vehicle lr=1.02")
        cmd = cmd.replace("ddk init ", "ddk init --block-s 20 ") if cmd.startswith("ddk init ") else cmd  # 2-minute logs
        _run(cmd, work)
    params = yaml.safe_load((work / "params.yaml").read_text())
    short = {"models": {"koopman": ["ddk"], "baselines": ["physics", "constant_velocity"]}}
    (work / "params.yaml").write_text(yaml.safe_dump(merge(merge(params, short), SMALL), sort_keys=False))
    _commit(work)
    _run(shlex.split(cmds[-1]), work)
    stages = _stages(work)
    assert {"train@ddk", "baseline@physics", "baseline@constant_velocity", "evaluate", "track@identified", "report"} <= stages
    assert not {s for s in stages if s.startswith(("train@", "baseline@"))} - {"train@ddk", "baseline@physics", "baseline@constant_velocity"}
    assert set(json.loads((work / "results/evaluate/metrics.json").read_text())) >= {"ddk", "physics", "constant_velocity"}
    physics = json.loads((work / "models/physics/config.json").read_text())
    groups = physics["training"]["physical_groups"]
    assert physics["config"]["lf"] == pytest.approx(1.58) and min(groups.values()) >= 0
    ident = physics["training"]["identification"]
    track = json.loads((work / "results/evaluate/track/metrics.json").read_text())
    report = (work / "results/report/report.md").read_text()
    assert "## Comparison" in report and "### physics" in report
    if ident["identified"]:  # a car with valid parameters, driven in closed loop
        _assert_identified(work)
    else:  # skipped, and said
        assert track["skipped"] and "do not identify" in track["skipped"] and not track["runs"]
        assert "## Closed-loop tracking: skipped" in report and "do not identify" in report
        rows = [line for line in report.splitlines() if line.startswith("| track |")]
        assert rows and "**skipped**" in rows[0]
    assert "Running stage" not in _run(["dvc", "repro"], work)  # nothing reruns: the skipped output is a real output
