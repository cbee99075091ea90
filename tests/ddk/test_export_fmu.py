"""ddk.export.fmu: the FMU, simulated by fmpy (a well-kept FMI library), predicts what the Python predictor predicts.

The oracle is `KoopmanPredictor.predict` given the history the FMU starts from (the initial
state repeated c times) and a recorded window's controls; the FMU is run by
`fmpy.simulate_fmu` (co-simulation, fixed step 0.02 s) and checked by fmpy's validator
(`fmpy.validation.validate_fmu`: the XML schema, variable names, ModelStructure, start values,
causality/variability combinations).
"""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")

from fmpy import read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from ddk.channels import DT, STATE  # noqa: E402
from ddk.export.fmu import FmuBuildError, export_fmu, fmi2_headers  # noqa: E402
from ddk.model import KoopmanNet, ModelConfig, load, save  # noqa: E402
from ddk.normalise import Normalisation  # noqa: E402
from tests.helpers.ingested import arc  # noqa: E402
from tests.helpers.models import tiny_koopman  # noqa: E402

CONTROLS = ("steer", "pedal")


def windows(n: int, steps: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """(initial state (6,), controls (steps, 2)) of recorded CTRV windows (tests.helpers.ingested: states and controls as logged)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        w = arc(
            steps + 1,
            x0=rng.uniform(-500, 500),
            y0=rng.uniform(-500, 500),
            yaw0=rng.uniform(-np.pi, np.pi),
            vx=rng.uniform(3, 25),
            vy=rng.uniform(-0.5, 0.5),
            r=rng.uniform(-0.3, 0.3),
        )
        out.append((w[list(STATE)].to_numpy()[0], w[list(CONTROLS)].to_numpy()[:steps]))
    return out


def simulate(fmu: Path, s0: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """The FMU's outputs at t = 0, DT, .. H DT (H + 1, 6) from initial state s0 under controls (H, 2), by fmpy."""
    H = len(controls)
    signal = np.zeros(H + 1, dtype=[("time", np.float64)] + [(c, np.float64) for c in CONTROLS])
    signal["time"] = np.arange(H + 1) * DT  # the times fmpy steps at (start + k * output_interval), so no interpolation
    for j, c in enumerate(CONTROLS):
        signal[c] = np.append(controls[:, j], controls[-1, j])  # the last row is never stepped over
    res = simulate_fmu(
        str(fmu),
        fmi_type="CoSimulation",
        stop_time=H * DT,
        output_interval=DT,
        input=signal,
        start_values={f"{name}_0": float(v) for name, v in zip(STATE, s0)},
        output=list(STATE),
    )
    assert np.allclose(res["time"], np.arange(H + 1) * DT)
    return np.stack([res[name] for name in STATE], axis=1)


def reference(model_dir: Path, s0: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """The Python predictor from the history the FMU starts from: s0 repeated c times."""
    p = load(model_dir)
    history = np.repeat(s0[None, None], p.history, axis=1)  # (1, c, 6)
    return p.predict(history, controls[None])[0]


def perturbed_model(directory: Path, kind: str, seed: int = 1, pose_scale: tuple[float, float] | None = None, **config: object) -> Path:
    """An untrained model whose every parameter is moved off its initial value (coupling, modes and
    all), with a normalisation that is not the identity, so every term of the C code counts (and the
    kinematic pose's velocity scale where given)."""
    import torch

    torch.manual_seed(seed)
    cfg = ModelConfig(**{"K": 8, "encoder_hidden": (8,), "decoder_hidden": (8, 8), "input_lag_s": (), **config})  # type: ignore[arg-type]
    net = KoopmanNet(cfg, kind=kind)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.02 * torch.randn_like(p))
    norm = Normalisation(
        tuple(STATE),
        CONTROLS,
        np.array([0.0, 0.0, 0.0, 12.0, 0.0, 0.0]),
        np.array([40.0, 20.0, 0.5, 8.0, 0.3, 0.2]),
        np.array([0.0, 0.1]),
        np.array([0.3, 0.5]),
    )
    save(net, norm, directory, pose_scale=None if pose_scale is None else np.array(pose_scale))
    return directory


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("fmu")
    model = tiny_koopman(folder / "model", input_lag_s=())
    return model, export_fmu(model, folder / "ddk.fmu")


def test_fmu_equals_the_python_predictor_over_recorded_windows(tiny: tuple[Path, Path]) -> None:
    model, fmu = tiny
    for s0, u in windows(4, 500):
        got, want = simulate(fmu, s0, u), reference(model, s0, u)
        assert got.shape == want.shape == (501, 6)
        # float64 on both sides; only the order of the sums differs (measured: about 1e-13 m over 10 s)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    "kind, config",
    [
        ("ddk", {"readout": "modes", "state_dynamics": "coupled", "pose": "kinematic", "activation": "tanh"}),
        ("ddk", {"readout": "modes", "state_dynamics": "coupled", "pose": "kinematic", "input_lag_s": (0.06, 0.1)}),  # the actuators' lag
        ("ddk", {"readout": "modes", "pose": "kinematic", "pose_scale": (0.99, 1.25)}),  # the kinematic pose's velocity scale
        ("ddk", {"readout": "residual", "canonical_frame": True, "pose": "kinematic", "activation": "silu"}),
        ("ddk", {"readout": "paper", "c": 3, "state_dynamics": "diagonal", "canonical_frame": True, "pose": "latent", "activation": "gelu"}),
        ("ddk_paper", {"activation": "relu"}),
        ("wddk", {"c": 2}),
        ("deepedmd", {}),
        ("lran", {"c": 2, "activation": "elu"}),
    ],
)
def test_every_variant_read_out_pose_and_frame(tmp_path: Path, kind: str, config: dict) -> None:
    model = perturbed_model(tmp_path / "model", kind, **config)
    fmu = export_fmu(model, tmp_path / "m.fmu")
    for s0, u in windows(2, 150, seed=3):
        np.testing.assert_allclose(simulate(fmu, s0, u), reference(model, s0, u), rtol=1e-9, atol=1e-9)


def test_fmu_passes_the_validator_and_holds_its_sources(tiny: tuple[Path, Path]) -> None:
    _, fmu = tiny
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    assert md.fmiVersion == "2.0" and md.coSimulation.modelIdentifier == "ddk"
    assert not md.coSimulation.canHandleVariableCommunicationStepSize
    assert md.defaultExperiment.stepSize == str(DT)
    by = {v.name: (v.causality, v.variability) for v in md.modelVariables}
    assert {n: by[n] for n in STATE} == {n: ("output", "discrete") for n in STATE}
    assert {n: by[n] for n in CONTROLS} == {n: ("input", "continuous") for n in CONTROLS}
    assert {n: by[f"{n}_0"] for n in STATE} == {n: ("parameter", "fixed") for n in STATE}
    with zipfile.ZipFile(fmu) as zf:
        names = set(zf.namelist())
    assert names == {"modelDescription.xml", "sources/ddk_fmu.c", "sources/ddk_model.h", "binaries/linux64/ddk.so"}


def test_fmu_rebuilt_from_its_own_sources_predicts_the_same(tiny: tuple[Path, Path], tmp_path: Path) -> None:
    model, fmu = tiny
    unpacked = tmp_path / "unpacked"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unpacked)
    library = unpacked / "binaries" / "linux64" / "ddk.so"
    library.unlink()
    # the command the header comment of sources/ddk_fmu.c gives
    cmd = ["gcc", "-std=c99", "-O3", "-fPIC", "-shared", "-I", str(fmi2_headers()), "ddk_fmu.c", "-o", str(library), "-lm"]
    subprocess.run(cmd, cwd=unpacked / "sources", check=True, capture_output=True)
    s0, u = windows(1, 200, seed=5)[0]
    np.testing.assert_allclose(simulate(unpacked, s0, u), reference(model, s0, u), rtol=1e-9, atol=1e-9)


def test_the_same_model_gives_the_same_fmu(tiny: tuple[Path, Path], tmp_path: Path) -> None:
    model, fmu = tiny
    assert export_fmu(model, tmp_path / "ddk.fmu").read_bytes() == fmu.read_bytes()


def _slave(fmu: Path, tmp: Path, s0: np.ndarray) -> tuple[FMU2Slave, dict[str, int]]:
    md = read_model_description(str(fmu))
    unpacked = fmpy.extract(str(fmu), unzipdir=str(tmp / "x"))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unpacked, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="t")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave.setReal([vr[f"{n}_0"] for n in STATE], [float(v) for v in s0])
    slave.exitInitializationMode()
    return slave, vr


def test_a_longer_step_holds_the_inputs_and_other_steps_are_refused(tiny: tuple[Path, Path], tmp_path: Path) -> None:
    model, fmu = tiny
    s0, u = windows(1, 10, seed=7)[0]
    slave, vr = _slave(fmu, tmp_path, s0)
    out = [vr[n] for n in STATE]
    slave.setReal([vr[c] for c in CONTROLS], [float(v) for v in u[0]])
    slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=3 * DT)  # three model steps, u[0] held
    held = reference(model, s0, np.repeat(u[:1], 3, axis=0))[-1]
    np.testing.assert_allclose(slave.getReal(out), held, rtol=1e-9, atol=1e-9)
    with pytest.raises(FMICallException):
        slave.doStep(currentCommunicationPoint=3 * DT, communicationStepSize=0.5 * DT)  # off the model's grid
    with pytest.raises(FMICallException):
        slave.setReal([vr["x_0"]], [1.0])  # the initial state is fixed once stepping
    np.testing.assert_allclose(slave.getReal(out), held, rtol=1e-9, atol=1e-9)  # a refused call changed nothing
    slave.terminate()
    slave.freeInstance()


def test_a_saved_fmu_state_replays_the_same_steps(tiny: tuple[Path, Path], tmp_path: Path) -> None:
    _, fmu = tiny
    s0, u = windows(1, 20, seed=9)[0]
    slave, vr = _slave(fmu, tmp_path, s0)
    out, inp = [vr[n] for n in STATE], [vr[c] for c in CONTROLS]

    def run(k0: int, k1: int) -> list[float]:
        for k in range(k0, k1):
            slave.setReal(inp, [float(v) for v in u[k]])
            slave.doStep(currentCommunicationPoint=k * DT, communicationStepSize=DT)
        return list(slave.getReal(out))

    run(0, 5)
    state = slave.deSerializeFMUstate(slave.serializeFMUstate(slave.getFMUstate()))
    first = run(5, 20)
    slave.setFMUstate(state)
    assert run(5, 20) == first  # bit for bit: the state is the whole of what evolves
    slave.freeFMUstate(state)
    slave.terminate()
    slave.freeInstance()


def test_no_compiler_is_refused_in_one_line_and_writes_nothing(tiny: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    model, _ = tiny
    monkeypatch.setenv("CC", "no-such-compiler")
    with pytest.raises(FmuBuildError, match="no C compiler 'no-such-compiler'"):
        export_fmu(model, tmp_path / "ddk.fmu")
    assert list(tmp_path.iterdir()) == []


def test_a_model_with_a_non_finite_weight_is_refused_naming_its_folder(tmp_path: Path) -> None:
    import torch

    model = tmp_path / "model"
    torch.manual_seed(0)
    net = KoopmanNet(ModelConfig(K=8, encoder_hidden=(8,), decoder_hidden=(8,), pose="kinematic", input_lag_s=()), kind="ddk")
    with torch.no_grad():
        net.B[0, 0] = float("nan")  # what a diverged training leaves
    save(net, Normalisation(tuple(STATE), CONTROLS, np.zeros(6), np.ones(6), np.zeros(2), np.ones(2)), model)
    with pytest.raises(FmuBuildError, match=f"{model}: the model holds a non-finite number"):
        export_fmu(model, tmp_path / "ddk.fmu")
    assert not (tmp_path / "ddk.fmu").exists()
