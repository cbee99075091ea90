"""Report stage: the tables hold the metrics.json numbers; best marked; unstable eigenvalues flagged;
the findings name the right winner and factor; replay stream next to batch; tracking as Table IX."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import save_file
from typer.testing import CliRunner

from ddk.modelfile import write_config
from pipeline.artifacts.replay import write_summary
from pipeline.artifacts.results import parse_metrics
from pipeline.channels import STATE
from pipeline.episodes.stage import EpisodesConfig, run_episodes
from pipeline.errors import InputError
from pipeline.evaluate import EvaluateConfig, run_evaluate
from pipeline.report import automatic_reading, fmt_modulus, run_report
from tests.helpers.artifacts import seal
from tests.helpers.ingested import CtrvOracle, CtrvWithSubsystem, make_logs


def _ddk_config(epochs: int, seconds: float, loss: float, kind: str = "ddk") -> dict:
    # the training summary as ddk/train.py writes it into config.json
    return {
        "kind": kind,
        "format_version": 1,
        "model": {"K": 4},
        "training": {
            "kind": kind,
            "epochs_run": epochs,
            "steps": 50 * epochs,
            "best_epoch": epochs - 1,
            "best_val_loss": loss,
            "stopped_by": "epochs",
            "seconds": seconds,
        },
    }


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("rep")
    make_logs(root / "in", n_logs=5, rows=200)
    run_episodes(
        root / "in", root / "ep", EpisodesConfig(seed=1, min_length_s=2.0, pose_horizon=20, window_steps=50, window_stride=25, history_rows=0)
    )
    rng = np.random.default_rng(0)
    models = {
        "ddk": CtrvWithSubsystem(
            bias=rng.uniform(0.01, 1, 6), subsystem_bias=rng.uniform(0.01, 1, 6), eigenvalues=np.array([0.99 + 0.05j, 0.99 - 0.05j, 1.003, 0.7])
        ),
        "edmdc": CtrvOracle(bias=rng.uniform(0.01, 1, 6), eigenvalues=np.array([0.95, 0.9 + 0.1j, 0.9 - 0.1j])),
    }
    run_evaluate(root / "ep", models, root / "ev", EvaluateConfig(horizons=(10, 20, 50), plot_windows=1))
    mdir = root / "models" / "ddk"
    mdir.mkdir(parents=True)
    save_file({"A": np.zeros((4, 4)), "B": np.zeros((4, 2)), "enc.w": np.zeros((3, 5))}, str(mdir / "weights.safetensors"))
    cfg = _ddk_config(12, 81.5, 0.0123)
    cfg["model"]["pose"] = "kinematic"  # chosen by model.pose auto, as ddk/train.py records it
    cfg["training"]["pose"] = {"chosen": "kinematic", "position_rmse_m": {"latent": 1.5, "kinematic": 0.75}, "windows": 32, "horizon_steps": 50}
    cfg["weights"] = {"file": "weights.safetensors", "sha256": hashlib.sha256((mdir / "weights.safetensors").read_bytes()).hexdigest()}
    write_config(mdir, cfg)
    seal(mdir, "train")
    wdir = root / "models" / "wddk"
    wdir.mkdir()
    save_file({"A": np.zeros((2, 2))}, str(wdir / "weights.safetensors"))
    wcfg = _ddk_config(5, 20.0, 0.5, "wddk")
    wcfg["model"]["pose"] = "auto"  # chosen per step: kinematic to step 14, latent from step 15 (0.3 s)
    wcfg["pose_readout"] = {"kinematic_weight": [1.0] * 15 + [0.0] * 16}
    wcfg["training"]["pose"] = {"chosen": "per_step", "rule": "choose", "position_rmse_m": {"latent": 1.5, "kinematic": 1.25, "per_step": 1.0}}
    write_config(wdir, wcfg)
    seal(wdir, "train")
    ingest = root / "ingested"
    ingest.mkdir()
    (ingest / "report.json").write_text(
        json.dumps(
            {
                "total": {
                    "logs": 2,
                    "frames_read": 1000,
                    "frames_decoded": 990,
                    "rejected": {"crc": 4, "unknown_id": 6, "duplicate": 0},
                    "gaps": 1,
                    "segments": 3,
                },
                "logs": [
                    {"log": "d/a.blf", "frames_read": 600, "gaps": 1, "segments": 2, "rejected": {"crc": 4, "unknown_id": 3}},
                    {"log": "d/b.blf", "frames_read": 400, "gaps": 0, "segments": 1, "rejected": {"unknown_id": 3}},
                ],
            }
        )
    )
    seal(ingest, "ingest")
    params = root / "params.yaml"
    params.write_text("episodes:\n  seed: 1\nevaluate:\n  horizons: [10, 20, 50]\n")
    return {"root": root, "ev": root / "ev", "models": root / "models", "ingest": ingest, "params": params}


def _sealed_replay(folder: Path, text: str) -> None:
    """A replay folder holding `text` as summary.json, sealed as the stage seals it (for summaries it would refuse)."""
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(text)
    seal(folder, "replay")


def _tables_after(md: str, heading: str) -> list[list[list[str]]]:
    """The Markdown tables (header, rows; no separator) after the line `heading`, up to the next heading."""
    lines = md.splitlines()
    i = lines.index(heading)
    tables, cur = [], []
    for line in lines[i + 1 :]:
        if line.startswith("#"):
            break
        if line.startswith("|"):
            cur.append([c.strip() for c in re.split(r"(?<!\\)\|", line.strip()[1:-1])])
        elif cur:
            tables.append(cur)
            cur = []
    if cur:
        tables.append(cur)
    return [[t[0]] + t[2:] for t in tables]


def _table_after(md: str, heading: str, skip: int = 0) -> list[list[str]]:
    return _tables_after(md, heading)[skip]


def _num(cell: str) -> float:
    return float(cell.strip("*").split(" [")[0].replace(",", ""))


def _interval(cell: str) -> tuple[float, float]:
    """'0.5878 [0.504, 0.685]' -> (0.504, 0.685)."""
    lo, hi = cell.strip("*").split(" [")[1].rstrip("]").split(", ")
    return float(lo), float(hi)


def _section(md: str, heading: str) -> str:
    rest = md[md.index(heading) + len(heading) :]
    return rest[: rest.find("\n## ")] if "\n## " in rest else rest


@pytest.fixture(scope="module")
def report(inputs: dict[str, Path]) -> str:
    path = run_report(
        inputs["ev"], inputs["ingest"], inputs["models"], inputs["params"], inputs["root"] / "out", track=inputs["root"] / "absent" / "metrics.json"
    )
    return path.read_text()


def test_rmse_tables_equal_metrics(inputs: dict[str, Path], report: str) -> None:
    metrics = json.loads((inputs["ev"] / "metrics.json").read_text())
    assert set(metrics) == {"ddk", "ddk-subsystem", "edmdc"}
    for name, m in metrics.items():
        rows = _table_after(report, f"### {name}")
        assert rows[0][0] == "steps (20 ms)" and rows[0][1] == "x [m]" and rows[0][6] == "ψ̇ [rad/s]"
        assert [r[0] for r in rows[1:]] == ["10 (0.2 s)", "20 (0.4 s)", "50 (1 s)"]
        for r, key in zip(rows[1:], ("0.2s", "0.4s", "1s")):
            for cell, ch in zip(r[1:], STATE):
                assert _num(cell) == pytest.approx(m[key][ch]["rmse"], rel=5e-4)
                assert _interval(cell) == pytest.approx((m[key][ch]["rmse_lo"], m[key][ch]["rmse_hi"]), rel=5e-3)
        maxes = _table_after(report, f"### {name}", skip=1)
        assert _num(maxes[3][1]) == pytest.approx(m["1s"]["x"]["max_abs"], rel=5e-4)


def test_comparison_marks_the_best(inputs: dict[str, Path], report: str) -> None:
    metrics = json.loads((inputs["ev"] / "metrics.json").read_text())
    rows = _table_after(report, "### 50 (1 s)")
    names = [r[0] for r in rows[1:]]
    assert names == list(metrics)
    for j, ch in enumerate(STATE, start=1):
        best = min(metrics, key=lambda n: metrics[n]["1s"][ch]["rmse"])
        bold = [r[0] for r in rows[1:] if r[j].startswith("**")]
        assert bold == [best]


def test_findings_in_the_report_come_from_its_metrics(inputs: dict[str, Path], report: str) -> None:
    metrics = json.loads((inputs["ev"] / "metrics.json").read_text())
    full = ["ddk", "edmdc"]  # rankings are among whole models; ddk-subsystem is compared with ddk
    geo = {n: np.sqrt(metrics[n]["1s"]["x"]["rmse"] * metrics[n]["1s"]["y"]["rmse"]) for n in full}
    best, other = sorted(full, key=geo.__getitem__)
    line = next(s for s in _section(report, "## Findings").splitlines() if s.startswith("- At **1 s**"))
    r = json.loads((inputs["ev"] / "ratios.json").read_text())["ratios"]["1s"]["positions"][other][best]
    assert r["ratio"] == pytest.approx(geo[other] / geo[best]) and r["lo"] > 1  # the order is supported: no "not distinguishable"
    assert f"positions: **{best}** best ({geo[best]:.3g} m), {geo[other] / geo[best]:.1f}× [{r['lo']:.3g}, {r['hi']:.3g}] lower than {other}" in line
    assert "**ddk is unstable**: 1 eigenvalue with |μ| > 1, max |μ| = 1.0030" in report
    assert "cannot be checked: no ddk, deepedmd, wddk, lran model was evaluated" in report  # kinds: test_ctrv


def test_eigenvalues_flagged_models_ingest_provenance(inputs: dict[str, Path], report: str) -> None:
    rows = _table_after(report, "## Eigenvalues of the linear latent models")
    by = {r[0]: r for r in rows[1:]}
    assert by["ddk"][4] == "**1 unstable**" and by["edmdc"][4] == "0 (stable)"
    assert float(by["ddk"][2]) == pytest.approx(1.003)
    assert f"- ddk: **1.0030 (unstable)**, {abs(0.99 + 0.05j):.4f} ×2, 0.7000" in report  # conjugate pair merged

    models = _table_after(report, "## Models")
    assert models[0] == ["model", "kind", "parameters", "training time [s]", "steps / epochs", "stopped by", "best val loss", "max \\|μ\\|", "note"]
    row = {r[0]: dict(zip(models[0], r)) for r in models[1:]}
    assert [r[0] for r in models[1:]] == ["ddk", "wddk"]
    assert row["ddk"]["parameters"] == str(16 + 8 + 15) and row["ddk"]["steps / epochs"] == "600 / 12"
    assert row["ddk"]["training time [s]"] == "81.5" and row["ddk"]["best val loss"] == "0.0123"
    assert row["ddk"]["kind"] == "ddk, 4 lifted" and row["ddk"]["stopped by"] == "epochs (best epoch 11)"
    assert row["ddk"]["max \\|μ\\|"] == "**1.0030**" and "unstable" in row["ddk"]["note"] and "sha256" not in row["ddk"]["note"]
    assert "fewer epochs than ddk (5 vs 12)" in row["wddk"]["note"] and "not in this evaluation" in row["wddk"]["note"]
    assert (
        "pose integrated from the predicted velocities, chosen on the validation windows (position RMSE 0.75 m, latent 1.5 m)" in row["ddk"]["note"]
    )
    assert (
        "pose read-out chosen per horizon step (position RMSE on the validation windows the weights were fitted on: 1 m, kinematic 1.25 m, latent 1.5 m)"
        in row["wddk"]["note"]
    )

    pose = _table_after(report, "## Pose read-out per horizon")
    assert pose[0] == ["model", "0.2s", "0.4s", "1s", "how"]
    by = {r[0]: r for r in pose[1:]}
    assert by["ddk"][1:4] == ["kinematic"] * 3 and "for every step" in by["ddk"][4]
    # wddk's horizons end at steps 10, 20, 50: kinematic, then latent (50 is past its 31 weights: the last one)
    assert by["wddk"][1:4] == ["kinematic", "latent", "latent"] and "switches at 0.3 s to latent" in by["wddk"][4]

    ingest = _tables_after(report, "## Ingest quality")
    totals = dict((r[0], r[1]) for r in ingest[0][1:])
    assert totals["frames read"] == "1,000" and totals["gaps"] == "1" and totals["segments"] == "3"
    assert totals["rejected"] == "crc 4, unknown id 6 (CAN ids not in the DBC)" and totals["coverage"] == "n/a"
    per_log = ingest[1]
    assert [r[0] for r in per_log[1:]] == ["a.blf"]  # b.blf only had frames of unknown ids: clean
    assert per_log[1][4] == "rejected crc 4; 1 gaps" and per_log[1][3] == "n/a"
    assert "1 of 2 logs had problems" in report
    assert "## CAN replay" not in report and "## Closed-loop tracking" not in report
    ran = {r[0]: r for r in _table_after(report, "## Optional stages")[1:]}
    assert ran["replay"][1] == "no" and "not part of this pipeline" in ran["replay"][2]
    assert ran["track"][1] == "no" and "absent does not exist" in ran["track"][2]
    sha = hashlib.sha256(inputs["params"].read_bytes()).hexdigest()[:16]
    assert sha in report and "horizons: [10, 20, 50]" in report


def test_plots_copied_and_linked(inputs: dict[str, Path], report: str) -> None:
    out = inputs["root"] / "out"
    links = [line[line.index("](") + 2 : -1] for line in report.splitlines() if line.startswith("![")]
    assert links[0] == "plots/rmse_vs_horizon.png" and "plots/eigenvalues.png" in links
    assert all((out / link).is_file() for link in links)


def test_step_zero_table_is_each_models_floor(inputs: dict[str, Path], report: str) -> None:
    """Oracle: the test models add a constant bias to every predicted step, step 0 included, so the
    step-0 row of each model is |bias| per channel (drawn as in the fixture); the plot is linked."""
    rng = np.random.default_rng(0)
    bias = {"ddk": rng.uniform(0.01, 1, 6), "ddk-subsystem": rng.uniform(0.01, 1, 6), "edmdc": rng.uniform(0.01, 1, 6)}
    rows = _table_after(report, "## Error from step 0")
    assert rows[0] == ["model", "step", *STATE]
    step0 = {r[0]: [_num(c) for c in r[2:]] for r in rows[1:] if r[1] == "0"}
    assert set(step0) == set(bias)
    for name, b in bias.items():
        np.testing.assert_allclose(step0[name], np.abs(b), rtol=2e-3)
    assert "![Error at each prediction step from step 0, all models](plots/step_error.png)" in report


def test_deterministic(inputs: dict[str, Path], report: str, tmp_path: Path) -> None:
    again = run_report(inputs["ev"], inputs["ingest"], inputs["models"], inputs["params"], tmp_path / "again", track=inputs["root"] / "absent")
    assert again.read_text() == report


# ---------------------------------------------------------------- the automatic reading on hand-made metrics


def _metrics(pos: dict[str, tuple[float, float]], vel: dict[str, tuple[float, float, float]], horizons=("2s", "10s")) -> dict:
    """model -> horizon -> channel -> rmse; yaw 0.1 everywhere; the 10 s values are the 2 s values x `grow`."""
    out: dict = {}
    for name in pos:
        for h in horizons:
            grow = 10.0 if h == "10s" else 1.0
            x, y = pos[name]
            vx, vy, r = vel[name]
            chans = dict(x=x, y=y, yaw=0.1, vx=vx, vy=vy, yaw_rate=r)
            out.setdefault(name, {})[h] = {c: {"rmse": v * grow, "rmse_pooled": v * grow, "max_abs": 3 * v * grow} for c, v in chans.items()}
    return out


POS = {"ddk": (1.0, 4.0), "deepedmd": (2.0, 8.0), "wddk": (4.0, 16.0), "lran": (8.0, 32.0), "constant_velocity": (10.0, 10.0)}
VEL = {"ddk": (0.2, 0.2, 0.2), "deepedmd": (0.1, 0.1, 0.1), "wddk": (0.4, 0.4, 0.4), "lran": (0.8, 0.8, 0.8), "constant_velocity": (0.5, 0.5, 0.5)}


def test_reading_names_winner_and_factor() -> None:
    m = _metrics(POS, VEL)
    s = automatic_reading(parse_metrics(m, "test"))
    # positions: geometric means ddk 2, deepedmd 4, wddk 8, lran 16, cv 10 (m): ddk best, 2x deepedmd, 5x cv
    assert s[0].startswith(
        "At **2 s** — positions: **ddk** best (2 m), 2.0× lower than deepedmd and 5.0× lower than "
        "constant velocity; velocities: **deepedmd** best, 2.0× lower than ddk and 5.0× lower than constant velocity."
    )
    assert "**ddk** ranks 1st/1st on positions and 2nd/2nd on velocities of 5 models (2 s / 10 s)." in s
    assert any(
        "ordering (DDK and DeepEDMD ahead of WDDK and LRAN on position) **holds** at every horizon "
        "(at 10 s: deepedmd 40 m, the worse of them, against wddk 80 m, the better of the others)" in x
        for x in s
    )


def test_reading_compares_the_winner_with_another_model_not_its_latent_pose_view() -> None:
    # ddk-latent_pose is ddk's network with the pose read from z: the same velocities, so ranking it second on
    # velocities would compare ddk with itself; the runner-up is the next other model (deepedmd: 1.5x on velocities,
    # geometric means 6 m against 2 m on positions), on positions too, where the view is 2x behind ddk
    pos = {**POS, "ddk-latent_pose": (2.0, 8.0), "deepedmd": (3.0, 12.0)}
    vel = {**VEL, "ddk": (0.1, 0.1, 0.1), "ddk-latent_pose": (0.1, 0.1, 0.1), "deepedmd": (0.15, 0.15, 0.15)}
    s = automatic_reading(parse_metrics(_metrics(pos, vel), "test"))
    assert "velocities: **ddk** best, 1.5× lower than deepedmd and 5.0× lower than constant velocity." in s[0]
    assert "positions: **ddk** best (2 m), 3.0× lower than deepedmd and 5.0× lower than constant velocity" in s[0]
    # the rankings count models, the view not as one of its own: 5 models (ddk, deepedmd, wddk, lran, cv)
    assert "**ddk** ranks 1st/1st on positions and 1st/1st on velocities of 5 models (2 s / 10 s)." in s


def test_reading_when_the_ordering_fails_and_cv_wins() -> None:
    pos = {**POS, "lran": (0.5, 0.5)}  # lran 0.5 m beats everything, constant velocity included
    vel = {**VEL, "constant_velocity": (0.01, 0.01, 0.01)}
    m = _metrics(pos, vel)
    m["ddk"]["10s"]["x"]["rmse"] = None  # a non-finite channel: ddk is not ranked at 10 s
    s = automatic_reading(parse_metrics(m, "test"))
    assert "positions: **lran** best (0.5 m), 4.0× lower than ddk and 20× lower than constant velocity" in s[0]
    assert "velocities: **constant velocity** best, 10× lower than deepedmd (no model beats the constant-velocity floor)" in s[0]
    assert "positions: **lran** best (5 m), 8.0× lower than deepedmd" in s[1]
    assert any(x.startswith("**ddk** ranks 2nd/n/a on positions") for x in s)
    assert any("**does not hold** at 2 s, 10 s (at 10 s: lran 5 m is not behind deepedmd 40 m)" in x for x in s)
    assert any(x == "**ddk** has non-finite errors at 10 s (left out of the rankings there)." for x in s)


def test_reading_flags_unstable_model_with_growth() -> None:
    m = _metrics(
        {"edmdc": (1.0, 1.0), "physics": (0.5, 0.5), "constant_velocity": (2.0, 2.0)},
        {"edmdc": (1, 1, 1), "physics": (1, 1, 1), "constant_velocity": (1, 1, 1)},
    )
    for c in STATE:
        m["edmdc"]["10s"][c]["rmse"] = 300.0  # grows 300x, the others 10x
    eigs = {"edmdc": np.array([1.02, 0.5, 1.001 + 0.01j, 1.001 - 0.01j]), "physics": np.array([1.0, 0.9])}
    s = automatic_reading(parse_metrics(m, "test"), eigenvalues=eigs)
    text = next(x for x in s if "edmdc is unstable" in x)
    assert f"3 eigenvalues with |μ| > 1, max |μ| = 1.0200 (a mode grows ×{1.02**500:.3g} over the 500 steps of 10 s)" in text
    assert "its position error grows 300× from 2 s to 10 s (physics, the best other model: 10×) and at 10 s is 60× physics's" in text
    assert not any("physics is unstable" in x for x in s)
    stable = automatic_reading(parse_metrics(m, "test"), eigenvalues={"physics": np.array([1.0, 0.9])})
    assert "No model has an eigenvalue outside the unit circle." in stable


def test_modulus_digits() -> None:
    assert fmt_modulus(1.00004) == "1.00004" and fmt_modulus(0.99999) == "0.99999"
    assert fmt_modulus(1.003) == "1.0030" and fmt_modulus(0.98455) == "0.9846" and fmt_modulus(1.0) == "1"
    assert fmt_modulus(1 + 3e-8) == "1.00000003"


def test_eigenvalue_list_is_capped(inputs: dict[str, Path], tmp_path: Path) -> None:
    ev = tmp_path / "ev"
    ev.mkdir()
    for name in ("metrics.json", "summary.json"):
        (ev / name).write_text((inputs["ev"] / name).read_text())
    mods = np.concatenate([[1.00004, 0.99999], np.linspace(0.9, 0.5, 18)])
    (ev / "eigenvalues.json").write_text(json.dumps({"ddk": {"real": list(mods), "imag": [0.0] * 20}}))
    seal(ev, "evaluate")
    md = run_report(ev, None, None, inputs["params"], tmp_path / "out").read_text()
    line = next(x for x in md.splitlines() if x.startswith("- ddk:"))
    assert line.startswith("- ddk: **1.00004 (unstable)**, 0.99999, 0.9000, ")
    assert line.count(",") == 8 and line.endswith(f"… 12 more ≤ {mods[8]:.4f}")
    row = {r[0]: r for r in _table_after(md, "## Eigenvalues of the linear latent models")[1:]}
    assert row["ddk"][2] == "1.00004" and row["ddk"][4] == "**1 unstable**"


# ---------------------------------------------------------------- replay: stream and batch from the real code


@pytest.fixture(scope="module")
def can_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Real CAN logs -> ingest -> episodes -> evaluate, and the same logs replayed on a virtual bus."""
    from ddk.baselines.constant import ConstantVelocity
    from pipeline.ingest.stage import run_ingest
    from pipeline.replay import ReplayConfig, replay_logs
    from tests.helpers.can_logs import Faults, write_files, write_log

    root = tmp_path_factory.mktemp("can")
    dbc, prof = write_files(root / "car")
    logs = root / "logs"
    faults = [Faults(), Faults(silent=(5.0, 5.6)), Faults(unknown_ids=7), Faults(out_of_order=3)]
    for i, f in enumerate(faults):
        write_log(logs / f"drive{i}.log", duration_s=10.0, seed=30 + i, faults=f)
    run_ingest(sorted(logs.iterdir()), dbc, prof, root / "ingested")
    run_episodes(
        root / "ingested",
        root / "ep",
        EpisodesConfig(
            seed=1,
            split={"train": 0.25, "val": 0.25, "test": 0.5},
            min_length_s=2.0,
            pose_horizon=20,
            window_steps=75,
            window_stride=40,
            history_rows=0,
        ),
    )
    models = {"cv": ConstantVelocity()}
    run_evaluate(root / "ep", models, root / "ev", EvaluateConfig(split="test", horizons=(25, 75), plots=False))
    summary = replay_logs([logs], dbc, prof, models, ReplayConfig(horizons=(25, 75)), episodes_dir=root / "ep", split="test")
    # batch side of the comparison: make one number differ, so the difference column is exercised
    metrics = json.loads((root / "ev" / "metrics.json").read_text())
    metrics["cv"]["0.5s"]["vx"]["rmse"] += 0.125
    (root / "ev" / "metrics.json").write_text(json.dumps(metrics))
    seal(root / "ev", "evaluate")
    write_summary(root / "replay", summary)
    params = root / "params.yaml"
    params.write_text("replay:\n  speed: 0\n")
    out = run_report(root / "ev", root / "ingested" / "report.json", None, params, root / "out", replay=root / "replay" / "summary.json")
    return {"root": root, "md": out, "summary": root / "replay" / "summary.json", "ev": root / "ev"}


def test_replay_stream_next_to_batch(can_run: dict[str, Path]) -> None:
    md = can_run["md"].read_text()
    summary = json.loads(can_run["summary"].read_text())
    batch = json.loads((can_run["ev"] / "metrics.json").read_text())
    tables = _tables_after(md, "## CAN replay: streaming against batch")
    rmse = tables[0]
    assert rmse[0][:3] == ["model", "steps (20 ms)", "source"] and rmse[0][-1] == "max \\|Δ\\|"
    assert [r[2] for r in rmse[1:]] == ["stream", "batch"] * 2
    for i, h in enumerate(("0.5s", "1.5s")):
        s_row, b_row = rmse[1 + 2 * i], rmse[2 + 2 * i]
        for j, ch in enumerate(STATE):
            assert _num(s_row[3 + j]) == pytest.approx(summary["metrics"]["cv"][h][ch]["rmse"], rel=5e-4)
            assert _num(b_row[3 + j]) == pytest.approx(batch["cv"][h][ch]["rmse"], rel=5e-4)
        want = max(abs(summary["metrics"]["cv"][h][c]["rmse"] - batch["cv"][h][c]["rmse"]) for c in STATE)
        assert _num(s_row[-1]) == pytest.approx(want, rel=5e-4, abs=1e-12)
    assert _num(rmse[1][-1]) == pytest.approx(0.125, rel=1e-3)  # the planted difference, at 0.5 s
    assert _num(rmse[3][-1]) < 1e-9  # the real stream and batch agree
    n = summary["windows"]["scored"]
    assert f"{n} windows scored on the stream, {n} in the batch evaluation" in md
    frames = dict((r[0], r[1]) for r in tables[2][1:])
    assert frames["received"] == f"{summary['frames']['received']:,}" and frames["dropped"] == "none"
    rej = {k: v for k, v in summary["frames"]["rejected"].items() if v}
    assert frames["rejected"] == ", ".join(f"{k.replace('_', ' ')} {v:,}" for k, v in rej.items())
    timing = tables[1]
    assert timing[0] == ["", "p50", "p99", "max", "mean"]
    assert _num(timing[1][1]) == pytest.approx(summary["timing"]["step_time_ms"]["p50"], rel=5e-4)
    assert "latency not measured" in md  # as fast as possible


def test_replay_summary_missing_parts_is_refused_in_one_line(can_run: dict[str, Path], tmp_path: Path) -> None:
    summary = json.loads(can_run["summary"].read_text())
    summary.pop("timing")
    _sealed_replay(tmp_path / "r", json.dumps(summary))  # write_summary refuses it: sealed by hand
    with pytest.raises(InputError, match=r"r/summary.json: timing: Field required"):
        run_report(can_run["ev"], None, None, can_run["root"] / "params.yaml", tmp_path / "o", replay=tmp_path / "r")
    _sealed_replay(tmp_path / "bad", "[1, 2]")
    with pytest.raises(InputError, match="bad/summary.json: .*valid dictionary"):
        run_report(can_run["ev"], None, None, can_run["root"] / "params.yaml", tmp_path / "o2", replay=tmp_path / "bad")


def test_real_ingest_report_lists_only_faulty_logs(can_run: dict[str, Path]) -> None:
    md = can_run["md"].read_text()
    rep = json.loads((can_run["root"] / "ingested" / "report.json").read_text())
    tables = _tables_after(md, "## Ingest quality")
    totals = dict((r[0], r[1]) for r in tables[0][1:])
    assert totals["frames read"] == f"{rep['total']['frames_read']:,}" and totals["gaps"] == str(rep["total"]["gaps"])
    listed = [r[0] for r in tables[1][1:]]
    # drive1 has a silent gap, drive3 out-of-order frames; drive0 is clean, drive2 only has frames of unknown ids
    assert listed == ["drive1.log", "drive3.log"]
    assert tables[1][1][4] == f"{rep['logs'][1]['gaps']} gaps" and tables[1][2][4] == "rejected out of order 3"
    assert totals["rejected"] == "unknown id 7 (CAN ids not in the DBC), out of order 3"


def test_all_clean_logs_are_one_line(inputs: dict[str, Path], tmp_path: Path) -> None:
    ing = tmp_path / "ingested"
    ing.mkdir()
    rec = {"frames_read": 10, "gaps": 0, "rejected": {"unknown_id": 2, "duplicate": 0}, "coverage": {"x": 1.0}, "error": None}
    (ing / "report.json").write_text(
        json.dumps(
            {"total": {"logs": 3, "frames_read": 30, "rejected": {"unknown_id": 6}}, "logs": [{"log": f"d/l{i}.blf", **rec} for i in range(3)]}
        )
    )
    seal(ing, "ingest")
    md = run_report(inputs["ev"], ing, None, inputs["params"], tmp_path / "out").read_text()
    sec = _section(md, "## Ingest quality")
    assert "All 3 logs were clean: no gaps, nothing rejected (besides 2 frames per log of CAN ids not in the DBC)." in sec
    assert len(_tables_after(md, "## Ingest quality")) == 1


# ---------------------------------------------------------------- tracking: Table IX


def _track_metrics() -> dict:
    def run(scale: float, ms: float | None, done: bool = True, fallbacks: int = 0) -> dict:
        base = dict(p2p=1.0, lateral=0.5, yaw=0.02, vx=0.3, vy=0.05, yaw_rate=0.01)
        return {
            "mean": {k: v * scale for k, v in base.items()},
            "max": {k: 4 * v * scale for k, v in base.items()},
            "step_ms": {"median": 1.5 * (ms or 0.1), "p99": 3 * (ms or 0.1), "max": 4.5 * (ms or 0.1)},
            "solve_ms": {"median": ms, "p99": 2 * ms, "max": 3 * ms} if ms else {},
            "smoothness": {"steer_rate_rms": 2.0 * scale, "steer_hf": 0.1 * scale, "pedal_rate_rms": 0.5 * scale, "pedal_hf": 0.01 * scale},
            "steps": 100,
            "completed": done,
            "fallbacks": {"infeasible": fallbacks} if fallbacks else {},
        }

    return {
        "ddk": {"10|10": {"r1": run(1.0, 2.0), "r2": run(3.0, 4.0, fallbacks=2)}, "20|20": {"r1": run(0.5, 5.0), "r2": run(0.7, 7.0)}},
        "ltv": {"10|10": {"r1": run(2.0, 10.0), "r2": run(0.1, 12.0, done=False)}},
        "pure_pursuit": {"-": {"r1": run(4.0, None), "r2": run(5.0, None)}},
    }


def _cells(line: str) -> list[str]:
    return [c.strip() for c in re.split(r"(?<!\\)\|", line.strip()[1:-1])]


def _times(cell: str) -> list[float]:
    return [] if cell in ("-", "–") else [float(x) for x in cell.split(" / ")]


def test_track_table_ix(inputs: dict[str, Path], tmp_path: Path) -> None:
    from matplotlib.figure import Figure

    from pipeline.artifacts import tracking

    runs = _track_metrics()
    tdir = tmp_path / "track"
    with tracking.writer(tdir) as w:  # as the track stage writes it: runs, and Table IX aggregated from them once
        w.write_json("metrics.json", tracking.tracking_dict(["r1", "r2"], runs, []))
        (w.path / "plots").mkdir()
        Figure().savefig(w.path / "plots" / "r1_path.png")
    md = run_report(inputs["ev"], None, None, inputs["params"], tmp_path / "out", track=tdir / "metrics.json").read_text()
    rows = _table_after(md, "## Closed-loop tracking (paper Table IX layout)")
    assert rows[0][:3] == ["stat", "controller", "N<sub>p</sub>\\|N<sub>c</sub>"] and rows[0][-2:] == ["fallbacks", "completed"]
    ours = rows[1:]
    assert len(ours) == 8
    head = rows[0]
    qp, fb, done = head.index("T<sub>s</sub> QP median / p99 / max [ms]"), head.index("fallbacks"), head.index("completed")
    smooth = head.index("δ̇ RMS [rad/s]")
    assert head[smooth : smooth + 4] == ["δ̇ RMS [rad/s]", "δ >2 Hz", "pedal rate RMS [1/s]", "pedal >2 Hz"]
    # the oracle: Table IX computed here from the runs (mean of the means, max of the maxes, median of the
    # median times, max of the p99 and max times, fallbacks summed), cell by cell
    names = {"ddk": "DDK-MPC", "ltv": "LTV-MPC", "pure_pursuit": "pure pursuit"}
    keys = [(c, h) for c, by_h in runs.items() for h in by_h]
    cols = ("p2p", "lateral", "yaw", "vx", "vy", "yaw_rate")
    for stat, fn in (("mean", np.mean), ("max", np.max)):
        mine = [r for r in ours if r[0] == stat]
        assert [(r[1], r[2].replace("\\|", "|")) for r in mine] == [(names[c], h) for c, h in keys]
        for r, (c, h) in zip(mine, keys):
            rs = list(runs[c][h].values())
            assert [_num(x) for x in r[3:9]] == pytest.approx([float(fn([x[stat][k] for x in rs])) for k in cols], abs=1e-3)
            smooth_keys = ("steer_rate_rms", "steer_hf", "pedal_rate_rms", "pedal_hf")
            want_smooth = [float(fn([x["smoothness"][k] for x in rs])) for k in smooth_keys]
            assert [float(x) for x in r[smooth : smooth + 4]] == pytest.approx(want_smooth, abs=1e-3)
            if all(x["solve_ms"] for x in rs):
                want = [
                    np.median([x["solve_ms"]["median"] for x in rs]),
                    max(x["solve_ms"]["p99"] for x in rs),
                    max(x["solve_ms"]["max"] for x in rs),
                ]
                assert _times(r[qp]) == pytest.approx(want, abs=5e-3)
            else:
                assert r[qp] == "–"
            assert r[fb] == str(sum(sum(x["fallbacks"].values()) for x in rs))
            assert r[done].strip("*") == f"{sum(x['completed'] for x in rs)}/{len(rs)}"
    mean = {(r[1], r[2]): r for r in ours if r[0] == "mean"}
    assert mean[("DDK-MPC", "10\\|10")][3] == "2.000"  # mean of 1.0 and 3.0
    assert mean[("DDK-MPC", "20\\|20")][3] == "**0.600**"  # lowest mean P2P, bold
    assert mean[("DDK-MPC", "10\\|10")][qp] == "3.00 / 8.00 / 12.00"  # median of medians, max of p99, max of max
    assert mean[("pure pursuit", "-")][qp] == "–"  # no QP
    assert mean[("DDK-MPC", "10\\|10")][fb] == "2" and mean[("LTV-MPC", "10\\|10")][done] == "**1/2**"
    assert mean[("DDK-MPC", "10\\|10")][smooth] == "4.000"  # steering rate RMS: mean of 2.0 and 6.0
    assert "Did not complete every reference: LTV-MPC 10|10." in md
    assert "![r1_path](plots/track/r1_path.png)" in md and (tmp_path / "out" / "plots" / "track" / "r1_path.png").is_file()
    ran = {r[0]: r for r in _table_after(md, "## Optional stages")[1:]}
    assert ran["track"][1:] == ["yes", "", "4 Table IX rows over 2 references"]


PLAN_CSV = """\
pipeline: {synth: [], can: [], csv: [csv], track: [identified]}
ingest: {logs: mycar, dbc: null, profile: mycar/profile.yaml}
models: {koopman: [ddk], baselines: [physics, edmdc]}
evaluate: {horizons: [10, 20, 50]}
"""


def test_the_report_says_which_stages_ran_and_why_from_the_plan(inputs: dict[str, Path], tmp_path: Path) -> None:
    """Oracle: the stage table written out by hand for PLAN_CSV (a CSV car, two baselines, an identified
    plant), row by row; an identified plant is named, with its own prediction error (the model's rows of
    the evaluation's metrics.json) and its plausibility warnings beside it."""
    from pipeline.artifacts import tracking

    params = tmp_path / "params.yaml"
    params.write_text(PLAN_CSV)
    stale = tmp_path / "replay"
    _sealed_replay(stale, "{}")  # left by an earlier CAN pipeline: never read (it would not even parse)
    plant = {
        "kind": "identified",
        "name": "identified plant (the physics baseline fitted to this car's training split)",
        "model": str(inputs["models"] / "edmdc"),
        "plausibility": {"ok": False, "checks": [], "warnings": ["physics fit implausible: rear cornering stiffness Cr/m = -3, expected > 0"]},
    }
    tdir = tmp_path / "track"
    with tracking.writer(tdir) as w:
        w.write_json("metrics.json", tracking.tracking_dict(["r1", "r2"], _track_metrics(), [], plant))
    md = run_report(inputs["ev"], None, None, params, tmp_path / "out", replay=stale, track=tdir).read_text()
    table = _table_after(md, "## Stages: what ran and why")
    rows = {r[0]: r for r in table[1:]}
    # every stage of dvc.yaml in pipeline order, one train@/baseline@ row per model PLAN_CSV names: no synth
    # (the user's logs), CSV ingest (no DBC), no replay (CSV has no frames), track on the identified plant
    assert [r[0] for r in table[1:]] == [
        "synth", "ingest", "episodes", "train@ddk", "baseline@physics", "baseline@edmdc", "evaluate", "replay", "track", "report",
    ]  # fmt: skip
    assert rows["synth"][1:3] == ["no", "the logs (mycar) are the user's, not simulated"]
    assert rows["ingest"][1:3] == ["yes", "CSV logs mapped by the profile's columns (no DBC)"]
    assert rows["episodes"][1:3] == rows["evaluate"][1:3] == rows["report"][1:3] == ["yes", "always"]
    assert rows["train@ddk"][1:3] == ["yes", "models.koopman"]
    assert rows["baseline@physics"][1:3] == rows["baseline@edmdc"][1:3] == ["yes", "models.baselines"]
    assert rows["replay"][1] == "no" and "CSV logs carry no CAN frames" in rows["replay"][2] and "earlier pipeline" in rows["replay"][2]
    track_why = "closed loop on an identified plant: the physics baseline fitted to this car's training split (not the real car)"
    assert rows["track"][1:] == ["yes", track_why, "4 Table IX rows over 2 references"]
    assert "## CAN replay" not in md
    track = _section(md, "## Closed-loop tracking (paper Table IX layout)")
    assert "Closed-loop P2P tracking on the identified plant (the physics baseline" in track
    assert "**physics fit implausible: rear cornering stiffness Cr/m = -3, expected > 0**" in track
    want = json.loads((inputs["ev"] / "metrics.json").read_text())["edmdc"]
    own = next(t for t in _tables_after(md, "## Closed-loop tracking (paper Table IX layout)") if t[0][0] == "steps (20 ms)")
    keys = sorted(want, key=lambda k: float(k.rstrip("s")))
    assert [r[0] for r in own[1:]] == [f"{round(float(k.rstrip('s')) / 0.02)} ({float(k.rstrip('s')):g} s)" for k in keys]
    for row, k in zip(own[1:], keys):
        assert [_num(c) for c in row[1:]] == pytest.approx([want[k][ch]["rmse"] for ch in STATE], rel=1e-3)


def test_a_stage_the_plan_runs_without_output_is_said_in_bold(inputs: dict[str, Path], tmp_path: Path) -> None:
    params = tmp_path / "params.yaml"
    params.write_text(PLAN_CSV.replace("can: [], csv: [csv]", "can: [can], csv: []").replace("dbc: null", "dbc: car.dbc"))
    md = run_report(inputs["ev"], None, None, params, tmp_path / "out", replay=tmp_path / "none", track=tmp_path / "none2").read_text()
    rows = {r[0]: r for r in _table_after(md, "## Stages: what ran and why")[1:]}
    assert rows["replay"][1] == "no" and rows["replay"][2].startswith("**expected (CAN logs") and "rerun the replay stage**" in rows["replay"][2]
    assert rows["synth"][1] == "no" and rows["ingest"][1] == "yes"


# ---------------------------------------------------------------- errors and CLI


def test_an_unsealed_evaluation_is_an_input_error(tmp_path: Path, inputs: dict[str, Path]) -> None:
    (tmp_path / "ev").mkdir()
    (tmp_path / "ev" / "metrics.json").write_text((inputs["ev"] / "metrics.json").read_text())
    with pytest.raises(InputError, match="ev: no manifest.json: .*rerun the evaluate stage"):
        run_report(tmp_path / "ev", None, None, inputs["params"], tmp_path / "out")


def test_bad_replay_json_is_an_input_error(tmp_path: Path, inputs: dict[str, Path]) -> None:
    _sealed_replay(tmp_path / "r", "{not json")
    with pytest.raises(InputError, match="r/summary.json: not valid JSON"):
        run_report(inputs["ev"], None, None, inputs["params"], tmp_path / "out", replay=tmp_path / "r")


def test_cli(inputs: dict[str, Path], tmp_path: Path) -> None:
    from pipeline.cli import app

    res = CliRunner().invoke(
        app,
        [
            "report",
            "--evaluate",
            str(inputs["ev"]),
            "--models",
            str(inputs["models"]),
            "--params",
            str(inputs["params"]),
            "--out",
            str(tmp_path / "r"),
            "--replay",
            str(tmp_path / "none.json"),
            "--track",
            str(tmp_path / "none.json"),
        ],
    )
    assert res.exit_code == 0, res.output
    md = (tmp_path / "r" / "report.md").read_text()
    assert "## Models" in md and "## CAN replay" not in md
    assert "none.json does not exist" in _section(md, "## Optional stages")


def test_the_report_names_the_latent_pose_rows_as_evaluate_does() -> None:
    from pipeline import evaluate
    from pipeline.report import findings

    assert findings.LATENT_POSE_SUFFIX == evaluate.LATENT_POSE_SUFFIX and findings.SUBSYSTEM_SUFFIX == evaluate.SUBSYSTEM_SUFFIX


def test_a_plant_the_data_do_not_identify_is_skipped_by_track_and_said_by_the_report(inputs: dict[str, Path], tmp_path: Path) -> None:
    """`ddk track --plant identified` on a physics model fitted to data that do not identify the car (issue 19)
    exits 0 with a skipped output (every file DVC expects), and the report says what was skipped and why."""
    from ddk.baselines.physics import PhysicsConfig, fit
    from pipeline.artifacts.models import save_model
    from pipeline.artifacts.tracking import read_tracking
    from tests.ddk.test_physics import TRUE, _poorly_excited
    from tests.helpers.cli import ddk

    profile = Path(__file__).resolve().parents[2] / "pipeline/synth/suv_profile.yaml"  # steering ratio 16, as TRUE's
    model = fit(_poorly_excited(), PhysicsConfig(steering_ratio=TRUE["ratio"], lf=1.35, lr=1.55))
    assert model.summary["identification"]["identified"] is False
    save_model(model, tmp_path / "physics", "baseline")
    tdir, params = tmp_path / "track", tmp_path / "params.yaml"
    params.write_text(PLAN_CSV)
    res = ddk(
        "track", "--plant", "identified", "--physics", tmp_path / "physics", "--profile", profile,
        "--episodes", tmp_path, "--out", tdir, "--params", params,
    )  # fmt: skip
    assert res.code == 0, res.describe()
    said = " ".join(" ".join(res.lines).split())  # the console wraps long lines
    assert said.startswith("track skipped:") and "do not identify" in said
    tr = read_tracking(tdir)
    assert tr.tracking.skipped and "do not identify" in tr.tracking.skipped and not tr.tracking.runs and not tr.plots
    assert (tdir / "plots").is_dir() and (tdir / "report.md").is_file()
    md = run_report(inputs["ev"], None, None, params, tmp_path / "out", track=tdir).read_text()
    rows = {r[0]: r for r in _table_after(md, "## Stages: what ran and why")[1:]}
    assert rows["track"][1] == "**skipped**" and "do not identify" in rows["track"][3]
    assert "## Closed-loop tracking: skipped" in md and "## Closed-loop tracking (paper Table IX layout)" not in md
    assert "## Comparison" in md  # the stages that worked are all there


def test_the_pose_table_says_each_models_read_out_per_horizon() -> None:
    """Issue 26 item 5: every model's pose source at each horizon: a blend with its weight at the horizon's last
    step and where it starts to lean latent, the fixed read-outs, and the baselines (no choice: kinematic or direct)."""
    from pipeline.artifacts.models import ModelSummary
    from pipeline.report.models import pose_section

    base = ModelSummary("m", "ddk", 16, 10, 1.0, 1, 1, None, "epochs", 1, 0.1, None)
    w = [1.0, *np.linspace(0.9, 0.1, 500)]  # leans latent (< 0.5) from step 251 (5.02 s) on
    infos = {
        "ddk": dataclasses.replace(base, pose="auto", pose_weights=tuple(w)),
        "ddk_paper": dataclasses.replace(base, kind="ddk_paper", pose="latent"),
        "physics": dataclasses.replace(base, kind="physics"),
        "edmdc": dataclasses.replace(base, kind="edmdc"),
        "constant_velocity": dataclasses.replace(base, kind="constant_velocity"),
    }
    md = pose_section(infos, {"2s": 100, "4s": 200, "10s": 500})
    table = [ln.strip("|").split("|") for ln in md.splitlines() if ln.startswith("|")]
    rows = {c[0].strip(): [x.strip() for x in c] for c in table[2:]}
    assert [x.strip() for x in table[0]] == ["model", "2s", "4s", "10s", "how"]
    assert rows["ddk"][1:4] == [f"blend, kinematic weight {w[h]:.2f}" for h in (100, 200, 500)]
    assert "leans latent (w < 0.5) over 5.02-10 s, kinematic elsewhere" in rows["ddk"][4]
    # The default run's shape (sensors that disagree): latent-leaning first, kinematic later. Steps 1..3 below 0.5
    # (0.02-0.06 s), then step 7 alone (0.14 s); the report once called such a model kinematic-leaning at every step.
    early = [1.0, 0.47, 0.48, 0.49, 0.5, 0.6, 0.7, 0.45, *[0.8] * 493]
    md = pose_section({"ddk": dataclasses.replace(base, pose="auto", pose_weights=tuple(early))}, {"2s": 100, "4s": 200, "10s": 500})
    how = [ln for ln in md.splitlines() if ln.startswith("| ddk")][0]
    assert "leans latent (w < 0.5) over 0.02-0.06 s, 0.14 s, kinematic elsewhere" in how and "at every step" not in how
    assert rows["ddk_paper"][1:4] == ["latent"] * 3 and rows["ddk_paper"][4] == "the paper's, fixed by the variant"
    assert rows["physics"][1:4] == ["kinematic"] * 3 and "integrated" in rows["physics"][4]
    assert rows["constant_velocity"][1:4] == ["kinematic"] * 3
    assert rows["edmdc"][1:4] == ["direct"] * 3 and "lifted state" in rows["edmdc"][4]


def test_where_ddk_still_loses_to_the_fitted_bicycle_the_reading_says_so() -> None:
    """Issue 26 item 3: on little data the physics prior may win; the findings name where (and only there)."""
    pos = {"ddk": (2.0, 2.0), "physics": (1.0, 1.0), "constant_velocity": (10.0, 10.0)}
    vel = {"ddk": (0.1, 0.1, 0.1), "physics": (0.2, 0.2, 0.2), "constant_velocity": (0.5, 0.5, 0.5)}
    s = automatic_reading(parse_metrics(_metrics(pos, vel), "test"))
    lost = [x for x in s if "still loses to the fitted bicycle" in x]
    # positions: ddk 2 m against the bicycle's 1 m at both horizons; velocities: ddk ahead, not named
    assert len(lost) == 1 and "positions at 2 s (2.0×" in lost[0] and "positions at 10 s (2.0×" in lost[0]
    assert "velocities" not in lost[0]
    # and per channel: x and y (2 m against 1 m), not the velocities, where ddk is ahead
    assert "; channel by channel: x at 2 s (2.0×" in lost[0] and "y at 10 s (2.0×" in lost[0]
    assert not any(f"{ch} at" in lost[0] for ch in ("vx", "vy", "yaw_rate"))
    even = automatic_reading(parse_metrics(_metrics({**pos, "ddk": (1.0, 1.0)}, vel), "test"))
    assert not any("still loses to the fitted bicycle" in x for x in even)


def test_the_models_table_says_how_much_data_ddk_saw_and_where_it_started() -> None:
    from pipeline.artifacts.models import ModelSummary
    from pipeline.report.models import models_table

    base = ModelSummary("ddk", "ddk", 16, 10, 1.0, 150, 7500, None, "epochs", 150, 0.1, None)
    started = dataclasses.replace(base, train_minutes=2.378, train_windows=5635, physics_start={"used": True, "pull_weight": 0.0})
    md = models_table(
        {"ddk": started, "other": dataclasses.replace(base, name="other", train_minutes=62.0, train_windows=180000)}, {}, ["ddk", "other"]
    )
    rows = {ln.split("|")[1].strip(): ln for ln in md.splitlines() if ln.startswith("| ")}
    assert "trained on 2.4 min of data, 5,635 windows; state block started at the fitted bicycle's linearisation" in rows["ddk"]
    assert "trained on 62.0 min of data, 180,000 windows" in rows["other"] and "fitted bicycle" not in rows["other"]


def test_a_ddk_in_curvature_coordinates_is_named_so_and_its_exports_are_said_to_be_refused(tmp_path: Path) -> None:
    """What the model file records (its model section) is what the summary carries; the Models table names the
    coordinates and the speed they are weighted at, and the exports section says the exports refuse it."""
    import torch

    from ddk.model import KoopmanNet, ModelConfig, save
    from ddk.normalise import Normalisation, in_curvature
    from pipeline.artifacts.models import ModelSummary, model_summary, writer
    from pipeline.report.models import models_table
    from pipeline.report.sections import exports_section

    torch.manual_seed(0)
    cfg = ModelConfig(K=8, encoder_hidden=(8,), decoder_hidden=(8,), coordinates="curvature", coordinate_speed=13.6)
    norm = Normalisation(("x", "y", "yaw", "vx", "vy", "yaw_rate"), ("steer", "pedal"), np.zeros(6), np.ones(6), np.zeros(2), np.ones(2))
    with writer(tmp_path / "ddk", "train") as w:
        save(KoopmanNet(cfg), in_curvature(norm, 13.6, 3.0), w.path)
    info = model_summary(tmp_path / "ddk")
    assert (info.coordinates, info.coordinate_speed) == ("curvature", 13.6)
    base = ModelSummary("ddk", "ddk", 16, 10, 1.0, 150, 7500, None, "epochs", 150, 0.1, None)
    md = models_table({"ddk": dataclasses.replace(base, coordinates="curvature", coordinate_speed=13.6), "other": base}, {}, ["ddk", "other"])
    rows = {ln.split("|")[1].strip(): ln for ln in md.splitlines() if ln.startswith("| ")}
    assert "lateral states in curvature coordinates (β = v_y / max(v_x, 1 m/s), κ = yaw rate / max(v_x, 1 m/s), weighted as" in rows["ddk"]
    assert "at 13.6 m/s; model.coordinates)" in rows["ddk"] and "curvature" not in rows["other"]
    curved = exports_section(coordinates="curvature")
    assert "`ddk export` refuses the model" in curved and "ddk export onnx --model" not in curved
    assert "ddk export onnx --model" in exports_section(coordinates="velocities")


def test_a_lagged_ddk_is_named_so_and_its_exports_are_said_to_be_refused(tmp_path: Path) -> None:
    from pipeline.artifacts.models import ModelSummary, model_summary
    from pipeline.report.models import models_table
    from pipeline.report.sections import exports_section
    from tests.helpers.models import tiny_koopman

    # what the model folder records is what the summary carries
    assert model_summary(tiny_koopman(tmp_path / "lagged", input_lag_s=(0.06, 0.1))).input_lag_s == (0.06, 0.1)
    assert model_summary(tiny_koopman(tmp_path / "plain", input_lag_s=())).input_lag_s == ()
    base = ModelSummary("ddk", "ddk", 16, 10, 1.0, 150, 7500, None, "epochs", 150, 0.1, None)
    md = models_table({"ddk": dataclasses.replace(base, input_lag_s=(0.06, 0.1)), "other": base}, {}, ["ddk", "other"])
    rows = {ln.split("|")[1].strip(): ln for ln in md.splitlines() if ln.startswith("| ")}
    assert "the commands through the actuators' first-order lags (60 ms, 100 ms; model.input_lag_s)" in rows["ddk"]
    assert "actuators'" not in rows["other"]
    lagged = exports_section(input_lag_s=(0.06, 0.1))
    assert "`ddk export fmu --model models/ddk --out ddk.fmu`" in lagged and "--out ddk_mpc.bin" not in lagged
    assert "the C DDK-MPC does not yet, and `ddk export mpc` refuses it" in lagged
    offered = exports_section(input_lag_s=(0.0, 0.0))
    assert "`ddk export onnx --model models/ddk --out ddk.onnx`" in offered and "`ddk export fmu --model models/ddk --out ddk.fmu`" in offered


def test_the_pose_table_gives_each_models_velocity_scale_or_why_there_is_none(tmp_path: Path) -> None:
    """Real physics model files (ddk.baselines.physics.fit with pose_scale) through model_summary: one fitted on the
    known bicycle's drives with v_x logged 1 % high carries its scale into the pose table; one fitted on drives too
    short for the scale's 2 s windows says why it has none; one without the key says neither."""
    from ddk.baselines.physics import PhysicsConfig, fit
    from pipeline.artifacts.models import model_summary, save_model
    from pipeline.report.models import pose_section
    from tests.ddk.test_physics import TRUE, _episodes

    eps = [(np.column_stack([s[:, :3], 1.01 * s[:, 3], s[:, 4:]]), u) for s, u in _episodes(n=2, T=1200)]
    cfg = PhysicsConfig(steering_ratio=TRUE["ratio"], lf=TRUE["lf"], lr=TRUE["lr"])
    short = [(s[a : a + 99], u[a : a + 99]) for s, u in eps for a in range(0, 1100, 99)]
    for name, model in (("scaled", fit(eps, cfg, pose_scale=True)), ("short", fit(short, cfg, pose_scale=True)), ("plain", fit(eps, cfg))):
        save_model(model, tmp_path / name, "baseline")
    infos = {name: dataclasses.replace(model_summary(tmp_path / name), name=name) for name in ("scaled", "short", "plain")}
    md = pose_section(infos, {"2s": 100, "4s": 200, "10s": 500})
    rows = {ln.split("|")[1].strip(): ln for ln in md.splitlines() if ln.startswith("| ")}
    sx = infos["scaled"].pose_scale[0]  # type: ignore[index]
    assert sx == pytest.approx(1 / 1.01, abs=1e-3) and f"scaled by s_x {sx:.4f}" in rows["scaled"]
    assert "no velocity scale fitted (no training segment longer than 100 steps" in rows["short"]
    assert "scaled by" not in rows["plain"] and "no velocity scale" not in rows["plain"]


def test_a_ddk_that_is_the_mean_of_trainings_says_so_and_its_exports_are_said_to_be_refused(tmp_path: Path) -> None:
    """What the first member's file records (training.members) is what the summary carries; the Models table names the
    members' seeds and the rule, and the exports section says the exports refuse it."""

    from pipeline.artifacts.models import ModelSummary, model_summary
    from pipeline.report.models import models_table
    from pipeline.report.sections import exports_section
    from tests.helpers.models import tiny_koopman, tiny_mean

    assert model_summary(tiny_koopman(tmp_path / "one")).members is None
    folder = tiny_mean(tmp_path / "ddk")
    info = model_summary(folder)
    assert (info.members, info.members_below_minutes) == ((0, 1000), 30.0)
    base = ModelSummary("ddk", "ddk", 16, 10, 1.0, 150, 7500, None, "epochs", 150, 0.1, None)
    md = models_table({"ddk": dataclasses.replace(base, members=(0, 1000), members_below_minutes=30.0), "other": base}, {}, ["ddk", "other"])
    rows = {ln.split("|")[1].strip(): ln for ln in md.splitlines() if ln.startswith("| ")}
    assert "the mean of 2 trainings (seeds 0, 1000: less than 30 min of training data; train.members)" in rows["ddk"]
    assert "trainings" not in rows["other"]
    meant = exports_section(members=2)
    assert "mean of 2 trainings" in meant and "`ddk export` refuses the model" in meant and "ddk export onnx --model" not in meant
