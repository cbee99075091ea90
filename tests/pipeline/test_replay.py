"""Replay onto a CAN bus -> streaming evaluation, against the batch path on the same log (the oracle)."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import can
import numpy as np
import pandas as pd
import pytest

from ddk.baselines.constant import ConstantVelocity  # noqa: E402
from ddk.predictor import Predictor
from pipeline.artifacts.models import save_model  # noqa: E402
from pipeline.channels import DT, STATE  # noqa: E402
from pipeline.decode.plan import compile_plan, load_dbc  # noqa: E402
from pipeline.episodes.stage import split_runs  # noqa: E402
from pipeline.errors import InputError
from pipeline.evaluate import aggregate, score_windows  # noqa: E402
from pipeline.ingest.stage import ingest_log  # noqa: E402
from pipeline.profile.load import load_profile  # noqa: E402
from pipeline.readers.registry import read_can_log  # noqa: E402
from pipeline.replay import ReplayConfig, messages_from_batch, paced, replay_logs, run_replay  # noqa: E402
from pipeline.replay.stream import StreamEvaluator, WindowScorer  # noqa: E402
from tests.helpers.can_logs import Faults, write_files, write_log
from tests.helpers.ingested import seal_ingested  # noqa: E402

HORIZONS = (25, 75)
STRIDE, FIRST = 60, 4


class Arc:
    """A deterministic history-2 predictor (constant-velocity arc from the mean of the last two states)."""

    kind = "test_arc"
    history = 2
    has_subsystem = True  # ddk.predictor.Subsystem

    def predict(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        s = states.copy()
        s[:, -1, 3:] = states[:, -2:, 3:].mean(axis=1) + 0.01 * controls[:, 0, :1]
        return ConstantVelocity().predict(s[:, -1:], controls)

    def predict_subsystem(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        # a second, different prediction, so "<name>-subsystem" scoring is checked too
        return ConstantVelocity().predict(states[:, -1:], 0.5 * controls)

    def save(self, directory: Path) -> None:  # pragma: no cover - not stored
        raise NotImplementedError


@pytest.fixture(scope="module")
def car(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    d = tmp_path_factory.mktemp("car")
    dbc, prof = write_files(d)
    return d, dbc, prof


def _stream(log: Path, dbc: Path, prof: Path, predictor, cfg: ReplayConfig = ReplayConfig()):
    profile = load_profile(prof)
    plan = compile_plan(load_dbc(dbc), profile.can_signals(), profile)
    rows: list = []
    sc = WindowScorer(predictor, HORIZONS, 2, None, STRIDE, FIRST)
    ev = StreamEvaluator(profile, plan, {"m": sc}, on_row=lambda k, s, v: rows.append((k * DT, s, *v)))
    run = run_replay(log, ev, cfg)
    return run, ev, sc, pd.DataFrame(rows, columns=["t", "segment", *profile.output_channels])


def _batch_metrics(df: pd.DataFrame, predictor) -> tuple[dict, int]:
    """The batch scorer on the batch-ingested rows, windows every STRIDE rows of each run from FIRST on."""
    runs, _ = split_runs("log", df)
    need, hmax = predictor.history - 1, max(HORIZONS)
    true, u, org, hist = [], [], [], []
    for run in runs:
        s = run.frame[list(STATE)].to_numpy()
        c = run.frame[["steer", "pedal"]].to_numpy()
        for start in range(FIRST, len(s) - hmax, STRIDE):
            true.append(s[start : start + hmax + 1])
            u.append(c[start : start + hmax])
            org.append(s[start, :3])
            hist.append(s[start - need : start])
    err = score_windows(np.array(true), np.array(u), np.array(org), predictor, np.array(hist))
    return aggregate(err, HORIZONS), len(true)


def _assert_same_rows(batch: pd.DataFrame, stream: pd.DataFrame) -> None:
    assert len(stream) == len(batch) > 0
    np.testing.assert_array_equal(np.rint(stream["t"] / DT), np.rint(batch["t"] / DT))
    np.testing.assert_array_equal(stream["segment"].to_numpy(), batch["segment"].to_numpy())
    for c in batch.columns.drop(["t", "segment"]):
        np.testing.assert_allclose(stream[c].to_numpy(), batch[c].to_numpy(), rtol=0, atol=1e-9, err_msg=c)


def _assert_same_metrics(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for h in a:
        for ch in STATE:
            for stat in ("rmse", "rmse_pooled", "max_abs"):
                assert a[h][ch][stat] == pytest.approx(b[h][ch][stat], rel=1e-9, abs=1e-12), (h, ch, stat)


def test_streaming_equals_batch_on_virtual_bus(car, tmp_path: Path) -> None:
    d, dbc, prof = car
    log = write_log(tmp_path / "drive.log", duration_s=14.0, seed=3)
    rep = ingest_log(log, dbc, prof, tmp_path / "ingested")
    batch = pd.read_parquet(rep.output)
    pred = Arc()
    run, ev, sc, stream = _stream(log, dbc, prof, pred)

    assert run.frames_sent == run.frames_read == run.frames_received and not run.dropped
    _assert_same_rows(batch, stream)
    want, n_windows = _batch_metrics(batch, pred)
    assert sc.counts.scored == n_windows >= 2
    _assert_same_metrics(sc.metrics(), want)
    st = ev.latency.step_time_ms()
    assert st["steps"] >= st["chunks"] > 0 and 0 < st["p50"] <= st["p99"] <= st["max"]


def test_gap_faults_new_segment_and_counts(car, tmp_path: Path) -> None:
    """A silent bus in the middle, unknown IDs, error frames, late frames: same rows and counts as batch."""
    d, dbc, prof = car
    faults = Faults(silent=(6.0, 6.6), unknown_ids=15, error_frames=4, out_of_order=8)
    log = write_log(tmp_path / "gap.log", duration_s=13.0, seed=5, faults=faults)
    rep = ingest_log(log, dbc, prof, tmp_path / "ingested")
    batch = pd.read_parquet(rep.output)
    run, ev, sc, stream = _stream(log, dbc, prof, ConstantVelocity())

    _assert_same_rows(batch, stream)
    assert stream["segment"].nunique() == 2  # the silence splits the run
    t0 = 1_700_000_000.0
    silent = (stream["t"] > t0 + 6.0) & (stream["t"] < t0 + 6.6)
    assert not silent.any()  # no made-up data inside the silence
    s = ev.summary()
    assert s["frames"]["rejected"] == rep.rejected
    assert s["frames"]["rejected"]["unknown_id"] == 15 and s["frames"]["rejected"]["error_frame"] == 4
    assert s["frames"]["rejected"]["out_of_order"] == 8
    assert s["grid"]["gaps"] == rep.gaps > 0 and s["grid"]["segments"] == rep.segments == 2
    want, n = _batch_metrics(batch, ConstantVelocity())
    assert sc.counts.scored == n
    _assert_same_metrics(sc.metrics(), want)


def test_chunking_does_not_change_results(car, tmp_path: Path) -> None:
    """Frame by frame (one 20 ms step per chunk), everything in one chunk, and ragged chunks: identical rows and errors."""
    d, dbc, prof = car
    log = write_log(tmp_path / "chunks.log", duration_s=11.0, seed=13, faults=Faults(silent=(5.0, 5.5), out_of_order=5, unknown_ids=5))
    profile = load_profile(prof)
    plan = compile_plan(load_dbc(dbc), profile.can_signals())
    msgs = list(messages_from_batch(read_can_log(log)[0]))
    rng = np.random.default_rng(0)
    cuts = np.sort(rng.choice(np.arange(1, len(msgs)), size=40, replace=False))

    def run(feed, chunk_frames: int = 512) -> tuple[np.ndarray, np.ndarray, StreamEvaluator]:
        rows: list = []
        ev = StreamEvaluator(
            profile, plan, {"m": WindowScorer(Arc(), HORIZONS, 2, None, STRIDE, FIRST)}, chunk_frames, on_row=lambda k, s, v: rows.append((k, s, *v))
        )
        feed(ev)
        ev.finish()
        return np.array(rows), ev.scorers["m"].errors(), ev

    one = run(lambda ev: [ev.feed(m) for m in msgs])
    whole = run(lambda ev: ev.feed_batch(msgs))
    ragged = run(lambda ev: [ev.feed_batch(part) for part in np.split(np.array(msgs, dtype=object), cuts)])
    # chunks of 3 frames cut steps anywhere: rows must wait until every source has passed them
    tiny = run(lambda ev: [ev.feed(m) for m in msgs], chunk_frames=3)
    assert one[2].latency.counts()["merged_chunks"] == 0  # frame by frame: every chunk one step
    assert whole[2].latency.counts()["chunks"] <= 2 and whole[2].latency.counts()["steps"] == one[2].latency.counts()["steps"]
    assert len(one[0]) > 400 and one[1].shape[0] >= 2
    for other in (whole, ragged, tiny):
        np.testing.assert_array_equal(other[0], one[0])  # bit for bit
        np.testing.assert_allclose(other[1], one[1], rtol=1e-12, atol=1e-12)
        assert other[2].summary()["frames"] == one[2].summary()["frames"]
        assert other[2].summary()["grid"] == one[2].summary()["grid"]


def test_episodes_mode_equals_evaluate_stage(car, tmp_path: Path) -> None:
    """--episodes: the stored test windows scored on the stream == `run_evaluate` on the stored rows (same windows)."""
    from pipeline.episodes.stage import EpisodesConfig, run_episodes
    from pipeline.evaluate import EvaluateConfig, run_evaluate

    d, dbc, prof = car
    logs = tmp_path / "logs"
    for i in range(4):
        write_log(logs / f"drive{i}.log", duration_s=10.0, seed=20 + i, faults=Faults(silent=(5.0, 5.6)) if i % 2 else Faults())
    for f in sorted(logs.iterdir()):
        ingest_log(f, dbc, prof, tmp_path / "ingested")
    seal_ingested(tmp_path / "ingested")
    ep = tmp_path / "episodes"
    # history_rows 0: a window may start at row 0, which Arc (history 2) cannot score: the evaluate
    # stage then skips it for every model, and so must the replay
    run_episodes(
        tmp_path / "ingested",
        ep,
        EpisodesConfig(
            seed=1,
            split={"train": 0.25, "val": 0.25, "test": 0.5},
            min_length_s=2.0,
            pose_horizon=20,
            window_steps=max(HORIZONS),
            window_stride=40,
            history_rows=0,
        ),
    )
    models: dict[str, Predictor] = {"arc": Arc(), "cv": ConstantVelocity()}
    want = run_evaluate(ep, models, tmp_path / "eval", EvaluateConfig(split="test", horizons=HORIZONS, plots=False, batch_size=3))
    ev_summary = json.loads((tmp_path / "eval" / "summary.json").read_text())

    got = replay_logs([logs], dbc, prof, models, ReplayConfig(horizons=HORIZONS), episodes_dir=ep, split="test")
    assert set(got["metrics"]) == set(want) == {"arc", "arc-subsystem", "cv"}
    for name in want:
        _assert_same_metrics(got["metrics"][name], want[name])
    test_logs = set(pd.read_parquet(ep / "test.parquet")["log"])
    assert len(test_logs) == 2 and len(got["logs"]) == 2 and len(got["logs_not_in_split"]) == 2
    assert got["windows"]["scored"] == ev_summary["windows"]["scored"] > 0
    skipped = ev_summary["windows"]["skipped"]["insufficient_history"]
    assert skipped > 0
    for name in want:
        w = got["windows"]["by_model"][name]
        assert w["scored"] == ev_summary["windows"]["scored"] and w["insufficient_history"] == skipped
        assert w["not_contiguous"] == w["incomplete"] == 0


def test_real_time_mode_reports_latency(car, tmp_path: Path) -> None:
    d, dbc, prof = car
    log = write_log(tmp_path / "rt.log", duration_s=3.0, seed=17)
    model = {"cv": ConstantVelocity()}
    s = replay_logs([log], dbc, prof, model, ReplayConfig(horizons=(25,), window_stride=STRIDE, speed=2.0))
    assert s["timing"]["mode"] == "real_time"
    lat, st = s["latency_ms"], s["timing"]["step_time_ms"]
    # Every 20 ms step of the 3 s log is timed; how many chunks the receiver needed depends on the
    # machine's load, so only that there were some (the pacing itself: test_paced_keeps_recorded_timing).
    assert lat["steps"] == st["steps"] > 140 and 0 < lat["chunks"] <= lat["steps"]
    assert lat["p50"] >= st["p50"] > 0  # latency counts the whole chunk; processing time divides it


class FakeClock:
    """perf_counter/sleep for can.MessageSync: sleeping advances the clock exactly, no wall time passes."""

    def __init__(self) -> None:
        self.now = 1000.0

    def perf_counter(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


def test_paced_keeps_recorded_timing(monkeypatch) -> None:
    import can
    import can.io.player

    clock = FakeClock()
    monkeypatch.setattr(can.io.player, "time", clock)
    msgs = [can.Message(timestamp=100.0 + 0.02 * i, arbitration_id=1, data=b"\0") for i in range(11)]
    out, at = [], []
    for m in paced(msgs, speed=2.0):
        out.append(m)
        at.append(clock.now - 1000.0)
    assert out == msgs  # the originals, in order
    # 20 ms apart in the log, 10 ms apart at 2x real time
    assert np.allclose(at, 0.01 * np.arange(11), atol=1e-9)
    clock.now = 1000.0
    assert list(paced(msgs, speed=0)) == msgs and clock.now == 1000.0  # 0: as fast as possible, never sleeps


def test_stop_ends_cleanly_with_what_it_has(car, tmp_path: Path) -> None:
    d, dbc, prof = car
    log = write_log(tmp_path / "long.log", duration_s=20.0, seed=7)
    profile = load_profile(prof)
    plan = compile_plan(load_dbc(dbc), profile.can_signals())
    stop = threading.Event()
    ev = StreamEvaluator(profile, plan, {"m": WindowScorer(ConstantVelocity(), HORIZONS, 2, None, STRIDE, FIRST)})

    def progress(p) -> None:
        if p.sent > p.total // 3:
            stop.set()  # what a Ctrl-C handler does

    run = run_replay(log, ev, ReplayConfig(speed=0.0), stop=stop, on_progress=progress, progress_every_s=0.0)
    assert run.interrupted and 0 < run.frames_sent < run.frames_read
    assert ev.finished and ev.rows > 0  # finished with the rows it had


def test_cli_writes_summary(car, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from pipeline.cli import app

    d, dbc, prof = car
    log = write_log(tmp_path / "cli.log", duration_s=9.0, seed=9)
    model = tmp_path / "models" / "cv"
    save_model(ConstantVelocity(), model, "baseline")
    params = tmp_path / "params.yaml"
    params.write_text(f"replay:\n  horizons: [{HORIZONS[0]}, {HORIZONS[1]}]\n  window_stride: {STRIDE}\n")
    out = tmp_path / "summary.json"
    res = CliRunner().invoke(
        app,
        [
            "replay",
            str(log),
            "--dbc",
            str(dbc),
            "--profile",
            str(prof),
            "--model",
            str(model),
            "--out",
            str(out),
            "--params",
            str(params),
            "--no-live",
        ],
    )
    assert res.exit_code == 0, res.output
    s = json.loads(out.read_text())
    assert s["frames"]["received"] == s["frames"]["read"] > 0 and not s["frames"]["dropped"]
    assert s["windows"]["scored"] >= 1 and set(s["metrics"]["cv"]) == {f"{h * DT:g}s" for h in HORIZONS}
    st = s["timing"]["step_time_ms"]
    assert s["timing"]["mode"] == "as_fast_as_possible" and s["latency_ms"] is None
    assert st["p99"] >= st["p50"] > 0 and st["steps"] >= st["chunks"] > 0


def test_bad_speed_and_interface_are_config_errors(car, tmp_path: Path) -> None:
    from pipeline.errors import ConfigError
    from pipeline.replay import open_bus

    with pytest.raises(ConfigError, match=r"replay.speed: Input should be greater than or equal to 0 \(got -1.0\)"):
        ReplayConfig(speed=-1.0)
    with pytest.raises(ConfigError, match="replay.clock: 'bus' uses receive times"):
        ReplayConfig(clock="bus", speed=0)
    assert ReplayConfig(horizons=(500, 100)).horizons == (100, 500)
    with pytest.raises(ConfigError):
        open_bus("no_such_interface", "x")


def _vcan0() -> bool:
    return Path("/sys/class/net/vcan0").exists()


@pytest.mark.skipif(not _vcan0(), reason="no vcan0 (modprobe vcan; ip link add dev vcan0 type vcan; ip link set up vcan0)")
def test_socketcan_vcan0_equals_batch(car, tmp_path: Path) -> None:
    d, dbc, prof = car
    log = write_log(tmp_path / "vcan.log", duration_s=8.0, seed=11)
    rep = ingest_log(log, dbc, prof, tmp_path / "ingested")
    batch = pd.read_parquet(rep.output)
    run, ev, sc, stream = _stream(log, dbc, prof, ConstantVelocity(), ReplayConfig(interface="socketcan", channel="vcan0", speed=0.0))
    assert run.frames_received == run.frames_sent == run.frames_read
    _assert_same_rows(batch, stream)


def test_two_buses_and_tx_frames_stream_equals_batch_exactly(car, tmp_path: Path) -> None:
    """The recorded bus and direction survive the virtual bus: the profile's bus rules give the batch rows, bit for bit."""
    d, dbc, prof = car
    clean = read_can_log(write_log(tmp_path / "clean.log", duration_s=9.0, seed=21))[0]
    msgs = []
    for i, m in enumerate(messages_from_batch(clean)):
        m.channel = "can0"
        msgs.append(m)
        if i % 3 == 0:  # a radar bus reusing the IDs with other payloads
            msgs.append(
                can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, data=bytes(len(m.data)), channel="can1", is_extended_id=False)
            )
        if i % 5 == 0:  # frames the logger's own node sent
            msgs.append(
                can.Message(
                    timestamp=m.timestamp,
                    arbitration_id=m.arbitration_id,
                    data=bytes([7]) * len(m.data),
                    channel="can0",
                    is_rx=False,
                    is_extended_id=False,
                )
            )
    log = tmp_path / "multi.log"
    with can.Logger(str(log)) as w:
        for m in msgs:
            w.on_message_received(m)
    bus_prof = tmp_path / "bus.yaml"
    bus_prof.write_text(prof.read_text() + "buses: {powertrain: can0, radar: can1}\ndefault_bus: powertrain\n")
    rep = ingest_log(log, dbc, bus_prof, tmp_path / "ingested")
    assert rep.rejected["other_bus"] > 0 and rep.rejected["transmitted"] > 0
    batch = pd.read_parquet(rep.output)
    assert batch.equals(pd.read_parquet(ingest_log(tmp_path / "clean.log", dbc, prof, tmp_path / "c").output))
    run, ev, sc, stream = _stream(log, dbc, bus_prof, ConstantVelocity())
    assert run.frames_received == run.frames_sent == len(msgs)
    assert ev.summary()["frames"]["rejected"] == rep.rejected
    assert len(stream) == len(batch)
    np.testing.assert_array_equal(np.rint(stream["t"].to_numpy() / DT).astype(np.int64), np.rint(batch["t"].to_numpy() / DT).astype(np.int64))
    for c in batch.columns.drop("t"):
        np.testing.assert_array_equal(stream[c].to_numpy(), batch[c].to_numpy(), err_msg=c)  # bit for bit


def test_replay_finds_and_names_logs_as_ingest_does(tmp_path: Path) -> None:
    """Oracle: ingest's own search (pipeline.readers.find_logs, subfolders included) and naming (log_stem):
    replay takes the same CAN logs, names them alike, and leaves a drive folder's table source off the bus."""
    from pipeline import readers
    from pipeline.ingest.stage import log_stem
    from pipeline.replay import can_logs
    from pipeline.replay.stage import log_stem as replay_stem

    write_log(tmp_path / "logs" / "d1" / "a.b.log", duration_s=1.0)
    write_log(tmp_path / "logs" / "c.log", duration_s=1.0)
    (tmp_path / "logs" / "d1" / "a.b_ins.csv").write_text("t,x\n0,1\n")
    found = can_logs([tmp_path / "logs"])
    assert found == [p for p in readers.find_logs(tmp_path / "logs") if p.suffix == ".log"] and len(found) == 2
    assert replay_stem is log_stem and [log_stem(p) for p in found] == ["c", "a.b"]
    with pytest.raises(InputError, match="a.b_ins.csv: not a CAN log"):
        can_logs([tmp_path / "logs" / "d1" / "a.b_ins.csv"])


def test_pose_kinematic_ddk_equals_batch_for_every_chunking(car, tmp_path: Path) -> None:
    """Issue 23 item 5: a Koopman model with pose kinematic (and its subsystem) scored on the stream equals the
    batch scorer on the batch-ingested rows (the oracle) whatever the chunking: frame by frame, one chunk,
    fixed sizes 1..200 frames, cuts at every frame boundary of one 20 ms step, seeded random cuts, and the
    threaded virtual-bus receiver (whose chunks follow the machine's load)."""
    from ddk.model import load as load_koopman
    from tests.helpers.models import tiny_koopman

    d, dbc, prof = car
    log = write_log(tmp_path / "kin.log", duration_s=7.0, seed=29, faults=Faults(silent=(3.0, 3.4), out_of_order=3))
    batch = pd.read_parquet(ingest_log(log, dbc, prof, tmp_path / "ingested").output)
    ddk = load_koopman(tiny_koopman(tmp_path / "ddk", seed=3))
    assert ddk.pose == "kinematic" and ddk.has_subsystem
    want, n_windows = _batch_metrics(batch, ddk)
    sub = _SubsystemView(ddk)
    want_sub, _ = _batch_metrics(batch, sub)
    assert n_windows >= 3
    profile = load_profile(prof)
    plan = compile_plan(load_dbc(dbc), profile.can_signals(), profile)
    msgs = list(messages_from_batch(read_can_log(log)[0]))
    step = np.floor(np.array([m.timestamp for m in msgs]) / DT + 1e-9)
    one_step = np.flatnonzero(step == step[len(step) // 2])  # the frames of one 20 ms step
    assert len(one_step) > 3

    def scorers() -> dict[str, WindowScorer]:
        return {
            "ddk": WindowScorer(ddk, HORIZONS, 2, None, STRIDE, FIRST),
            "sub": WindowScorer(ddk, HORIZONS, 2, None, STRIDE, FIRST, subsystem=True),
        }

    def check(scs: dict[str, WindowScorer], what: str) -> None:
        for name, w in (("ddk", want), ("sub", want_sub)):
            assert scs[name].counts.scored == n_windows, (what, name)
            m = scs[name].metrics()
            assert m is not None
            try:
                _assert_same_metrics(m, w)
            except AssertionError as exc:
                raise AssertionError(f"{what}, {name}: {exc}") from None

    def fed(cuts: np.ndarray | list[int], what: str) -> None:
        scs = scorers()
        ev = StreamEvaluator(profile, plan, scs)
        for part in np.split(np.array(msgs, dtype=object), np.asarray(cuts, dtype=np.int64)):
            ev.feed_batch(list(part))
        ev.finish()
        check(scs, what)

    rng = np.random.default_rng(23)
    n = len(msgs)
    fed([], "one chunk")
    for size in (1, 3, 19, 200):
        fed(list(range(size, n, size)), f"chunks of {size}")
    for i in one_step[1:7]:  # a cut inside one step, at each of its frame boundaries, with random cuts elsewhere
        fed(sorted({int(i), *rng.choice(np.arange(1, n), 30, replace=False).tolist()}), f"cut at frame {i}")
    for trial in range(4):
        fed(np.sort(rng.choice(np.arange(1, n), int(rng.integers(5, 400)), replace=False)), f"random cuts {trial}")
    for trial in range(2):
        scs = scorers()
        ev = StreamEvaluator(profile, plan, scs)
        run = run_replay(log, ev, ReplayConfig(horizons=HORIZONS))
        assert run.frames_received == run.frames_read
        check(scs, f"virtual bus {trial} ({ev.latency.counts()})")


class _SubsystemView:
    """A predictor whose predict is another's subsystem rollout: `_batch_metrics` scores `<name>-subsystem` with it."""

    def __init__(self, p) -> None:
        self.p, self.kind, self.history = p, p.kind + "-subsystem", p.history

    def predict(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        return self.p.predict_subsystem(states, controls)


def test_a_per_step_pose_model_equals_batch_on_the_stream(car, tmp_path: Path) -> None:
    """Issue 26 item 2: a Koopman model whose pose read-out is chosen per horizon step (kinematic to step 9, a blend,
    then latent) scored on the stream equals the batch scorer on the batch-ingested rows, in one chunk and frame by frame."""
    from ddk.model import load as load_koopman
    from tests.helpers.models import tiny_koopman

    d, dbc, prof = car
    log = write_log(tmp_path / "mix.log", duration_s=5.0, seed=31)
    batch = pd.read_parquet(ingest_log(log, dbc, prof, tmp_path / "ingested").output)
    weights = np.r_[np.ones(10), np.linspace(1, 0, 11), np.zeros(10)]
    ddk = load_koopman(tiny_koopman(tmp_path / "ddk", seed=3, pose_weights=weights))
    assert ddk.pose == "auto" and ddk.pose_weights is not None
    want, n_windows = _batch_metrics(batch, ddk)
    kin, _ = _batch_metrics(batch, ddk.with_pose("kinematic"))
    assert n_windows >= 2 and kin != want  # the read-out matters here, so equality below is not trivial
    profile = load_profile(prof)
    plan = compile_plan(load_dbc(dbc), profile.can_signals(), profile)
    msgs = list(messages_from_batch(read_can_log(log)[0]))
    for cuts, what in (([], "one chunk"), (list(range(1, len(msgs))), "frame by frame")):
        sc = WindowScorer(ddk, HORIZONS, 2, None, STRIDE, FIRST)
        ev = StreamEvaluator(profile, plan, {"ddk": sc})
        for part in np.split(np.array(msgs, dtype=object), np.asarray(cuts, dtype=np.int64)):
            ev.feed_batch(list(part))
        ev.finish()
        m = sc.metrics()
        assert sc.counts.scored == n_windows and m is not None, what
        _assert_same_metrics(m, want)
