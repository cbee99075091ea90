"""Closed-loop tracking on the synthetic SUV: every controller completes the demanding course."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from ddk.config import build
from ddk.ltv_mpc import affine_latent_model, linearise
from ddk.mpc import MpcConfigError
from ddk.normalise import Normalisation
from ddk.readout import fit_latent_readout
from pipeline.artifacts.models import save_model
from pipeline.artifacts.tracking import read_tracking
from pipeline.channels import STATE
from pipeline.errors import ConfigError
from pipeline.synth.vehicle import SuvPlant, VehicleParams
from pipeline.track import (
    Setup,
    TrackConfig,
    bicycle_from_vehicle,
    hand_made_course,
    lateral_errors,
    references_from_episodes,
    run_track,
    write_outputs,
)
from pipeline.track.car import suv_car
from pipeline.track.controllers import Output
from pipeline.track.loop import run_closed_loop
from pipeline.track.references import Reference

NORM = Normalisation(
    state_names=STATE,
    control_names=("steer", "pedal"),
    state_center=np.array([0, 0, 0, 12.0, 0, 0]),
    state_scale=np.array([16.0, 4.0, 0.6, 8.0, 0.5, 0.4]),
    control_center=np.zeros(2),
    control_scale=np.array([8.0, 1.0]),
)


def linear_surrogate() -> SimpleNamespace:
    """A stand-in for a trained DDK model: the bicycle linearised once at 12 m/s, z = [s_n; 1] (LTI)."""
    Ad, Bd, w = linearise(bicycle_from_vehicle(VehicleParams()), np.array([0, 0, 0, 12.0, 0, 0]), np.array([0.0, 0.1]), 0.02)
    lm = affine_latent_model(Ad, Bd, w, NORM)
    return SimpleNamespace(
        A=lm.A, B=lm.B, history=1, input_lag=None, pose_scale=None, encode=lambda s: np.concatenate([s[:, -1], np.ones((len(s), 1))], axis=1)
    )


def _mean_step_m(states: np.ndarray) -> float:
    """The mean distance a reference moves in one grid step [m]: its speed times 20 ms."""
    return float(np.mean(np.hypot(*np.diff(states[:, :2], axis=0).T)))


def test_lateral_error_is_the_distance_to_the_polyline() -> None:
    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    pts = np.array([[5.0, 2.0], [12.0, 5.0], [-3.0, 4.0], [11.0, 11.0]])
    np.testing.assert_allclose(lateral_errors(pts, path), [2.0, 2.0, 5.0, np.sqrt(2.0)])


def test_references_from_episodes_are_time_indexed_windows() -> None:
    n = 400
    df = pd.DataFrame({"episode": np.repeat([1, 2], n), **{c: np.tile(np.arange(n, dtype=float), 2) for c in STATE}})
    refs = references_from_episodes(df, 2, 4.0, seed=3)
    assert len(refs) == 2 and all(r.states.shape == (201, 6) for r in refs)
    assert all(np.all(np.diff(r.states[:, 0]) == 1.0) for r in refs)  # contiguous rows
    with pytest.raises(ConfigError):
        references_from_episodes(df, 1, 100.0, seed=0)
    # the preview is the episode's next rows, contiguous with the scored window
    refs = references_from_episodes(df, 2, 4.0, seed=3, preview_steps=30)
    for r in refs:
        assert r.preview.shape == (30, 6)
        np.testing.assert_array_equal(r.preview[:, 0], r.states[-1, 0] + 1.0 + np.arange(30))


def _replay(reference: Reference):
    """A controller that applies the reference's own logged controls, step by step."""
    logged = iter(reference.controls)
    return lambda state, horizon, u_prev: (next(logged), float("nan"))


def test_the_closed_loop_starts_the_car_as_the_reference_drove_it() -> None:
    # Oracle: the reference's own controls, replayed, drive its states back. Exactly on the hand-made course (driven
    # from settled actuators on the same plant); closely on a window opening mid-bend, whose actuators the closed loop
    # starts at the first logged controls: from straight wheels the yaw rate of the same window is off by 0.16 rad/s.
    ref = hand_made_course()
    trace = run_closed_loop(SuvPlant(dt=0.002), _replay(ref), ref, 10)
    np.testing.assert_allclose(trace.states, ref.states, rtol=0, atol=1e-9)
    window = Reference("in_the_bend", ref.states[300:500], controls=ref.controls[300:499])
    assert abs(window.states[0, 5]) > 0.5 and abs(window.controls[0, 0]) > 3  # mid-bend: 0.68 rad/s, wheel at 4 rad
    trace = run_closed_loop(SuvPlant(dt=0.002), _replay(window), window, 10)
    assert np.abs(trace.states[:, 5] - window.states[:, 5]).max() < 0.02
    straight = dataclasses.replace(window, controls=np.empty((0, 2)))  # no logged controls: the wheels start at 0
    logged = iter(window.controls)
    trace = run_closed_loop(SuvPlant(dt=0.002), lambda s, h, u: (next(logged), float("nan")), straight, 10)
    assert np.abs(trace.states[:, 5] - window.states[:, 5]).max() > 0.1


def test_ltv_mpc_gets_a_pose_scale_where_ddks_model_has_one() -> None:
    """Oracle: training segments of the car's own bicycle with vx logged 1 % high: LTV-MPC's fitted scale s_x is
    1 / 1.01 (to the 1 %-fast start's own drift) and metrics.json lists it beside DDK's; a model without a scale gives
    LTV-MPC none and no `pose_scale` key; a run without LTV-MPC lists DDK's alone."""
    from ddk.ltv_mpc import bicycle_step

    car = suv_car()
    rng = np.random.default_rng(3)
    segments = []
    for _ in range(2):
        t = np.arange(400) * 0.02
        u = np.column_stack([2.0 * np.sin(0.6 * t + rng.uniform(0, 6)), 0.1 + 0.05 * np.sin(0.3 * t)])
        s = np.zeros((401, 6))
        s[0, 3] = rng.uniform(10, 14)
        for k in range(400):
            s[k + 1] = bicycle_step(car.bicycle, s[k], u[k], 0.02)
        s[:, 3] *= 1.01
        segments.append((s, np.vstack([u, u[-1:]])))
    ref = references_from_episodes(
        pd.DataFrame(
            {"episode": 1, **{c: segments[0][0][:, i] for i, c in enumerate(STATE)}, "steer": segments[0][1][:, 0], "pedal": segments[0][1][:, 1]}
        ),
        1,
        2.0,
        seed=0,
    )[0]
    cfg = TrackConfig(horizons=(10,), references=0, output="paper", compare_outputs=False, controllers=("ltv",))
    scaled = SimpleNamespace(**{**vars(linear_surrogate()), "pose_scale": np.array([0.99, 1.05])})
    metrics, _ = run_track([ref], cfg, model=scaled, normalisation=NORM, train_segments=segments)
    assert metrics["pose_scale"]["ddk"] == [0.99, 1.05]
    assert metrics["pose_scale"]["ltv"][0] == pytest.approx(1 / 1.01, abs=1e-3)
    plain, _ = run_track([ref], cfg, model=linear_surrogate(), normalisation=NORM, train_segments=segments)
    assert "pose_scale" not in plain
    alone, _ = run_track([ref], dataclasses.replace(cfg, controllers=("pure_pursuit",)), model=scaled, normalisation=NORM, train_segments=segments)
    assert alone["pose_scale"] == {"ddk": [0.99, 1.05]}


def test_beside_a_ddk_in_curvature_coordinates_ltv_mpc_plans_in_the_episodes_units() -> None:
    """DDK-MPC plans in its model's normalisation (curvature coordinates: a map LTV-MPC's affine model cannot take);
    LTV-MPC in the episodes' (`ltv_normalisation`): its closed loop is, to the bit, the one it drives with those
    units alone."""
    from ddk.normalise import in_curvature

    ref = hand_made_course()
    cfg = TrackConfig(horizons=(20,), references=0, output="paper", compare_outputs=False, controllers=("ltv",))
    alone, alone_traces = run_track([ref], cfg, model=linear_surrogate(), normalisation=NORM)
    curved = in_curvature(NORM, 25.0, 3.0)
    beside, beside_traces = run_track([ref], cfg, model=linear_surrogate(), normalisation=curved, ltv_normalisation=NORM)
    a, b = alone_traces["ltv"]["20|20"][ref.name][0], beside_traces["ltv"]["20|20"][ref.name][0]
    np.testing.assert_array_equal(a.controls, b.controls)
    assert beside["runs"]["ltv"]["20|20"][ref.name]["completed"]
    with pytest.raises(MpcConfigError, match="needs a normalisation in velocities, got curvature"):
        run_track([ref], cfg, model=linear_surrogate(), normalisation=curved)


def test_all_controllers_complete_the_two_bend_course(tmp_path) -> None:
    ref = hand_made_course()
    assert ref.states[:, 3].max() - ref.states[:, 3].min() > 10.0  # strong braking is in it
    cfg = TrackConfig(horizons=(20,), references=0, output="paper", compare_outputs=False)
    metrics, traces = run_track([ref], cfg, model=linear_surrogate(), normalisation=NORM)
    runs = metrics["runs"]
    for name, key in (("ddk", "20|20"), ("ltv", "20|20"), ("pure_pursuit", "-")):
        m = runs[name][key][ref.name]
        assert m["completed"] and m["steps"] == len(ref.states) - 1
        trace, errs = traces[name][key][ref.name]
        assert np.all(errs["lateral"] <= errs["p2p"] + 1e-9)  # nearest point is never farther than the matched one
        assert np.all(np.abs(trace.controls[:, 1]) <= 1.0)
        assert np.all(np.abs(trace.controls[:, 0]) <= VehicleParams().max_steering_wheel + 1e-9)
        assert m["step_ms"]["median"] > 0
    assert runs["ltv"]["20|20"][ref.name]["mean"]["p2p"] < 0.5
    # A bound from the reference, not from the controller: half the distance the reference moves in one 20 ms
    # step at the speed it drives (mean 0.225 m a step: 0.113 m). P2P compares the car with the reference point of
    # the same time, so a car half a step behind its reference in time already misses it; a controller that
    # steers nothing or holds its pedal leaves the course by metres in the bends. (Measured: DDK-MPC 0.083 m
    # with this single linearisation at 12 m/s, LTV-MPC 0.028 m.)
    assert runs["ddk"]["20|20"][ref.name]["mean"]["p2p"] < 0.5 * _mean_step_m(ref.states)
    assert runs["pure_pursuit"]["-"][ref.name]["mean"]["lateral"] < 0.3
    out = tmp_path / "track"
    files = write_outputs(out, metrics, traces, [ref])
    stored = read_tracking(out).tracking  # through the artifacts layer: sealed, checked, typed
    assert stored.references == [ref.name] and stored.runs["ltv"]["20|20"][ref.name].completed
    assert "| mean | DDK-MPC | 20\\|20 |" in (out / "report.md").read_text()
    agg = {r.controller: r for r in stored.table_ix}
    # one reference: Table IX's row is that run's own numbers
    assert agg["ltv"].mean["p2p"] == pytest.approx(runs["ltv"]["20|20"][ref.name]["mean"]["p2p"], rel=1e-12)
    assert agg["ltv"].max["vx"] == pytest.approx(runs["ltv"]["20|20"][ref.name]["max"]["vx"], rel=1e-12)
    assert agg["ddk"].solve_ms is not None and agg["pure_pursuit"].solve_ms is None
    assert all((out / f).stat().st_size > 0 for f in files) and (out / "manifest.json").is_file()


def test_config_rejects_unknown_controller() -> None:
    with pytest.raises(ConfigError):
        TrackConfig(controllers=("ddk", "lqr"))


def surrogate_segments(model: SimpleNamespace, count: int, steps: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Physical (states, controls) generated by the surrogate itself, each from pose (0, 0, 0) (the surrogate is
    linear in its own vehicle frame only, so each segment is one window in that frame)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        u_phys = np.stack([rng.normal(0.0, 2.0, steps), rng.uniform(-0.3, 0.3, steps)], axis=1)
        s0 = np.array([0, 0, 0, rng.uniform(5.0, 20.0), rng.normal(0, 0.1), rng.normal(0, 0.1)])
        z = np.concatenate([NORM.normalise_state(s0), [1.0]])
        S = []
        for k in range(steps):
            S.append(NORM.denormalise_state(z[:6]))
            z = model.A @ z + model.B @ NORM.normalise_control(u_phys[k])
        out.append((np.array(S), u_phys))
    return out


def test_least_squares_readout_of_a_linear_latent_model_is_the_state_selection() -> None:
    """Oracle: when the latent model generated the data, rolled-out latents are exact, so C_ls = [I 0], d = 0."""
    model = linear_surrogate()
    segs = surrogate_segments(model, count=60, steps=16)
    C, d, report = fit_latent_readout(model, NORM, segs, horizon=15, windows=100, seed=1, ridge=0.0)
    np.testing.assert_allclose(C[:, :6], np.eye(6), atol=1e-6)
    np.testing.assert_allclose(C[:, 6], 0.0, atol=1e-6)  # the constant latent never varies: minimum-norm weight 0
    np.testing.assert_allclose(d, 0.0, atol=1e-6)
    assert max(report["rmse_normalised"]["least_squares"].values()) < 1e-6
    with pytest.raises(ValueError, match="no training segment"):
        fit_latent_readout(model, NORM, segs, horizon=16, windows=10, seed=1)  # no segment is long enough


def test_actuator_bounds_are_normalised_as_the_data_pipeline_normalised_controls() -> None:
    vp = VehicleParams()
    setup = Setup(TrackConfig(control_bounds="actuator"), suv_car(), NORM, None)
    mpc = setup.mpc(10)
    np.testing.assert_allclose(NORM.denormalise_control(np.array(mpc.u_min)), [-vp.max_steering_wheel, -1.0])
    np.testing.assert_allclose(NORM.denormalise_control(np.array(mpc.u_max)), [vp.max_steering_wheel, 1.0])
    assert Setup(TrackConfig(control_bounds="normalised"), suv_car(), NORM, None).mpc(10).u_min == (-1.0, -1.0)
    with pytest.raises(ConfigError):
        TrackConfig(output="decoder")  # type: ignore[arg-type]  # deliberately no output: the runtime check under test


def test_cli_refuses_a_model_without_a_latent_linear_model(tmp_path) -> None:
    # A baseline has no A, B, encoder: a one-line error naming the model, not an AttributeError.
    from typer.testing import CliRunner

    from ddk.baselines.constant import ConstantVelocity
    from pipeline.cli import app

    save_model(ConstantVelocity(0.02), tmp_path / "cv", "baseline")
    res = CliRunner().invoke(app, ["track", "--episodes", str(tmp_path), "--model", str(tmp_path / "cv"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "no latent linear model" in res.output and str(tmp_path / "cv") in res.output


def test_linearised_output_of_a_linear_readout_tracks_as_the_constant_readout() -> None:
    """Oracle: a read-out that is linear, y = [I 0] z, linearises to itself along any trajectory, so DDK-MPC with
    output linearised and the pose read from z must fly the course exactly as with the paper's C = [I 0] (same
    runs, same controls)."""
    model = linear_surrogate()
    K = model.A.shape[0]
    C = np.eye(6, K)
    model.read_linearised = lambda Z, rows=slice(None): ((np.asarray(Z) @ C.T)[:, rows], np.tile(C[rows], (len(Z), 1, 1)))
    ref = hand_made_course()
    ref = type(ref)(ref.name, ref.states[:250])  # the first bend: enough to steer and brake
    runs = {}
    for output in ("paper", "linearised"):
        cfg = TrackConfig(horizons=(15,), references=0, controllers=("ddk",), output=output, pose="latent", compare_outputs=False, anchor=False)
        metrics, traces = run_track([ref], cfg, model=model, normalisation=NORM)
        runs[output] = traces["ddk"]["15|15"][ref.name][0].controls
    np.testing.assert_allclose(runs["linearised"], runs["paper"], atol=1e-8)
    del model.read_linearised
    with pytest.raises(ConfigError, match="linearised"):
        run_track([ref], TrackConfig(horizons=(15,), references=0, controllers=("ddk",), output="linearised"), model=model, normalisation=NORM)


def test_track_mpc_section_reaches_both_mpcs() -> None:
    for solver in ("daqp", "osqp"):
        cfg = build(TrackConfig, {"mpc": {"solver": solver, "rho": 7.0}}, "p.yaml: track")
        mpc = Setup(cfg, suv_car(), NORM, None).mpc(10)
        assert (mpc.solver, mpc.rho, mpc.n_p, mpc.n_c) == (solver, 7.0, 10, 10)
        assert mpc.q == TrackConfig().mpc.q  # the rest of track.mpc keeps the shipped values
    with pytest.raises(ConfigError, match="track.mpc.solver"):
        build(TrackConfig, {"mpc": {"solver": "cplex"}}, "p.yaml: track")
    with pytest.raises(ConfigError, match="n_p is set by track.horizons"):
        build(TrackConfig, {"mpc": {"n_p": 12}}, "p.yaml: track")
    with pytest.raises(ConfigError, match=r"track.mpc.du_min: exceeds track.mpc.du_max"):
        build(TrackConfig, {"mpc": {"du_min": [0.6, -0.5]}}, "p.yaml: track")
    assert build(TrackConfig, {"pure_pursuit": {"kp": 1.0}}, "p.yaml: track").pure_pursuit.kp == 1.0
    with pytest.raises(ConfigError, match="track.pure_pursuit.pp_kp: unknown parameter"):
        build(TrackConfig, {"pure_pursuit": {"pp_kp": 1.0}}, "p.yaml: track")
    with pytest.raises(ConfigError, match="readout_nominal"):
        TrackConfig(readout_nominal="future")  # type: ignore[arg-type]  # deliberately invalid: the runtime check under test


def test_ddk_mpc_with_a_kinematic_pose_runs_beside_its_latent_pose_and_both_complete() -> None:
    """pose kinematic with output linearised (the defaults) or least_squares: the run list holds ddk and, with
    compare_outputs, ddk_latent_pose (same read-out, pose read from z) before the other outputs;
    both fly the first bend of the course on the linear surrogate. The observer needs [0, 1]."""
    model = linear_surrogate()
    C = np.eye(6, model.A.shape[0])
    model.read_linearised = lambda Z, rows=slice(None): ((np.asarray(Z) @ C.T)[:, rows], np.tile(C[rows], (len(Z), 1, 1)))
    segs = surrogate_segments(model, count=60, steps=16)
    ref = hand_made_course()
    ref = type(ref)(ref.name, ref.states[:200])
    cfg = TrackConfig(horizons=(15,), references=0, controllers=("ddk",), readout_horizon=15, readout_windows=200)
    assert (cfg.pose, cfg.output, cfg.compare_outputs) == ("kinematic", "linearised", True)
    runs: list[tuple[Output, list[str]]] = [("linearised", ["ddk_paper", "ddk_least_squares"]), ("least_squares", ["ddk_paper", "ddk_linearised"])]
    for output, others in runs:
        metrics, _ = run_track([ref], dataclasses.replace(cfg, output=output), model=model, normalisation=NORM, readout_data=segs)
        assert list(metrics["runs"]) == ["ddk", "ddk_latent_pose", *others]
        for name in ("ddk", "ddk_latent_pose"):
            m = metrics["runs"][name]["15|15"][ref.name]
            assert m["completed"] and m["mean"]["p2p"] < 0.5 * _mean_step_m(ref.states)  # as on the whole course (0.18 m here)
    with pytest.raises(ConfigError, match="observer"):
        build(TrackConfig, {"observer": 1.5}, "params.yaml: track")


def test_runs_spread_over_worker_processes_drive_the_same_trajectories_as_in_process() -> None:
    """Oracle: the in-process run (workers 1). Each run drives its own controller and plant, so the runs spread
    over two forked workers must give the same states, controls and metrics bit for bit, in the same order;
    only the wall-clock timings (step_ms, solve_ms) may differ."""
    ref = hand_made_course()
    ref = type(ref)(ref.name, ref.states[:150])
    other = type(ref)("short", ref.states[:100])
    results = {
        w: run_track(
            [ref, other],
            TrackConfig(horizons=(10, 15), references=0, output="paper", compare_outputs=False, workers=w),
            model=linear_surrogate(),
            normalisation=NORM,
        )
        for w in (1, 2)
    }
    (m1, t1), (m2, t2) = results[1], results[2]
    assert list(m2["runs"]) == list(m1["runs"]) == ["ddk", "ltv", "pure_pursuit"]
    for name, by_h in t1.items():
        assert list(t2[name]) == list(by_h)
        for h, by_ref in by_h.items():
            assert list(t2[name][h]) == list(by_ref)
            for r, (trace, errs) in by_ref.items():
                trace2, errs2 = t2[name][h][r]
                np.testing.assert_array_equal(trace2.states, trace.states)
                np.testing.assert_array_equal(trace2.controls, trace.controls)
                assert all(np.array_equal(errs2[k], v) for k, v in errs.items())
                untimed = {k: v for k, v in m1["runs"][name][h][r].items() if k not in ("step_ms", "solve_ms")}
                assert {k: v for k, v in m2["runs"][name][h][r].items() if k not in ("step_ms", "solve_ms")} == untimed


def test_the_closed_loops_run_on_one_blas_and_torch_thread_and_give_the_threads_back() -> None:
    import torch
    from threadpoolctl import threadpool_info

    from pipeline.track.loop import one_thread

    before_torch = torch.get_num_threads()
    before_blas = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    with one_thread():
        assert torch.get_num_threads() == 1
        assert all(i["num_threads"] == 1 for i in threadpool_info() if i["user_api"] == "blas")
    assert torch.get_num_threads() == before_torch
    assert [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"] == before_blas
