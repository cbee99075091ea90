"""A trained Koopman model as an FMI 2.0 co-simulation FMU: generated C, compiled for this platform, no Python at run time.

The FMU steps the model's own 20 ms grid (`ddk.channels.DT`): inputs the controls (named as the
model's normalisation names them, e.g. steer and pedal), outputs the six states, parameters the
initial state (`<state>_0`). At start the encoder's history of c frames is the initial state
repeated c times; the Python predictor given that history predicts the same trajectory
(tests/ddk/test_export_fmu.py holds them equal). Per step it does what
`KoopmanPredictor.predict` does over a horizon: the normalisation, z' = A z + B u, the model's
read-out, the kinematic pose where the model integrates it, the canonical frame where it uses
one; in float64.

The FMU (a zip) holds modelDescription.xml, sources/ (templates/ddk_fmu.c, the same for every
model, and the generated ddk_model.h: sizes, weights as static arrays, normalisation) and
binaries/<platform>/<modelIdentifier>.so built from them, so a user can rebuild it for another
platform from sources/ alone. The FMI 2.0 headers are the standard's, taken from fmpy's package
at build time (the `export` extra).
"""

from __future__ import annotations

import hashlib
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from torch import nn

from ddk.channels import DT
from ddk.errors import DdkError
from ddk.mlp import mlp_layers
from ddk.model import KoopmanPredictor, load

TEMPLATE = "ddk_fmu.c"
MODEL_HEADER = "ddk_model.h"

# The activation codes of templates/ddk_fmu.c (DDK_ACT_*), by the torch module ddk.mlp builds.
_ACTIVATION_CODES: dict[type[nn.Module], str] = {
    nn.ReLU: "DDK_ACT_RELU",
    nn.ELU: "DDK_ACT_ELU",
    nn.Tanh: "DDK_ACT_TANH",
    nn.GELU: "DDK_ACT_GELU",
    nn.SiLU: "DDK_ACT_SILU",
}
_READOUT_CODES = {"paper": "DDK_READOUT_PAPER", "residual": "DDK_READOUT_RESIDUAL", "modes": "DDK_READOUT_MODES"}
# Descriptions with the unit of each state (DESIGN.md, 'Channels, units, frames'): what a tool shows beside the name.
_STATE_DESCRIPTIONS = {
    "x": "position x in the fixed frame [m]",
    "y": "position y in the fixed frame [m]",
    "yaw": "heading in the fixed frame [rad]",
    "vx": "longitudinal velocity, body frame [m/s]",
    "vy": "lateral velocity, body frame [m/s]",
    "yaw_rate": "yaw rate [rad/s]",
}
# fmi2 platform folder and shared-library suffix (FMI 2.0 section 2.1.2), by Python's platform name.
_PLATFORMS = {"linux": ("linux64", ".so"), "darwin": ("darwin64", ".dylib")}


class FmuBuildError(DdkError):
    """The FMU cannot be built here: no C compiler, no FMI headers (fmpy), an unsupported platform or model."""


@dataclass(frozen=True)
class FmuSources:
    """What goes into an FMU's sources/ and modelDescription.xml, before compiling."""

    model_identifier: str
    guid: str
    header: str  # ddk_model.h
    template: str  # ddk_fmu.c
    model_description: str  # modelDescription.xml


def fmi2_headers() -> Path:
    """The folder with the FMI 2.0 standard's headers (fmi2Functions.h, ...) as fmpy ships them."""
    try:
        import fmpy
    except ImportError:
        raise FmuBuildError("building an FMU needs the FMI 2.0 headers from fmpy: pip install 'ddk-vehicle[export]'") from None
    folder = Path(fmpy.__file__).parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise FmuBuildError(f"{folder}: fmpy's package has no fmi2Functions.h (an fmpy without its c-code folder)")
    return folder


def _identifier(stem: str) -> str:
    """A C identifier from a file name: the modelIdentifier names the library and must be one."""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", stem) or "ddk"
    return f"_{ident}" if ident[0].isdigit() else ident


def _num(x: float) -> str:
    if not np.isfinite(x):
        raise FmuBuildError(f"the model holds a non-finite number ({x}): nothing to export")
    return repr(float(x))  # the shortest text that reads back as the same float64 (C's strtod rounds correctly)


def _array(name: str, values: np.ndarray) -> str:
    """`static const double name[..]` (2-D arrays keep their shape) with every value exact."""
    a = np.asarray(values, dtype=np.float64)
    dims = "".join(f"[{d}]" for d in a.shape)
    if a.ndim == 2:
        body = ",\n".join("    {" + ", ".join(_num(v) for v in row) + "}" for row in a)
    else:
        body = "    " + ", ".join(_num(v) for v in a.ravel())
    return f"static const double {name}{dims} = {{\n{body}\n}};\n"


def _mlp(name: str, seq: nn.Sequential) -> tuple[str, int, int]:
    """The C arrays and the ddk_layer table of an `ddk.mlp.mlp`; its number of layers and widest layer."""
    parts, rows, widest = [], [], 0
    for i, (W, b, act) in enumerate(mlp_layers(seq)):
        if act is None:
            code = "DDK_ACT_NONE"
        elif type(act) in _ACTIVATION_CODES and not (isinstance(act, nn.GELU) and act.approximate != "none"):
            code = _ACTIVATION_CODES[type(act)]
        else:
            raise FmuBuildError(f"activation {act!r} has no C counterpart in {TEMPLATE}")
        parts += [_array(f"{name}_Wt{i}", W.T), _array(f"{name}_b{i}", b)]  # (in, out): templates/ddk_fmu.c sums columns
        rows.append(f"    {{{W.shape[1]}, {W.shape[0]}, &{name}_Wt{i}[0][0], {name}_b{i}, {code}}}")
        widest = max(widest, *W.shape)
    table = f"static const ddk_layer {name}[] = {{\n" + ",\n".join(rows) + "\n};\n"
    return "".join(parts) + table, len(rows), widest


def _elu_alpha(*seqs: nn.Sequential | None) -> float:
    alphas = {float(m.alpha) for s in seqs if s is not None for m in s if isinstance(m, nn.ELU)}
    if len(alphas) > 1:
        raise FmuBuildError(f"ELUs with different alphas {sorted(alphas)}: {TEMPLATE} has one")
    return alphas.pop() if alphas else 1.0


def model_header(predictor: KoopmanPredictor, guid: str) -> str:
    """ddk_model.h for a Koopman model: what templates/ddk_fmu.c reads as the model."""
    cfg, net, norm = predictor.config, predictor.net, predictor.normalisation
    if not norm.affine:
        raise FmuBuildError(f"a model in {norm.coordinates} coordinates: the generated C applies center and scale alone, not that map")
    kinematic = predictor.step_pose == "kinematic"  # a per-step read-out exports one (ddk.pose_readout.exported_pose)
    lines = [
        f"/* Generated by ddk.export.fmu from a trained {predictor.kind} model: do not edit; export the model again. */",
        f'#define DDK_GUID "{guid}"',
        f"#define DDK_M {cfg.m}",
        f"#define DDK_N {cfg.n}",
        f"#define DDK_K {cfg.K}",
        f"#define DDK_C {cfg.c}",
        f"#define DDK_CONCAT_STATE {int(net.variant.concat_state)}",
        f"#define DDK_N_FEATURES {0 if net.encoder is None else cfg.K - (cfg.m if net.variant.concat_state else 0)}",
        f"#define DDK_READOUT {_READOUT_CODES[cfg.readout]}",
        f"#define DDK_POSE_KINEMATIC {int(kinematic)}",
        f"#define DDK_CANONICAL_FRAME {int(cfg.canonical_frame)}",
        f"#define DDK_DT {_num(DT)}",
        f"#define DDK_ELU_ALPHA {_num(_elu_alpha(net.encoder, net.decoder))}",
        # the kinematic pose's velocity scale (train.pose_scale); absent: the velocities as they are
        *(
            [f"#define DDK_POSE_SCALE_X {_num(predictor.pose_scale[0])}", f"#define DDK_POSE_SCALE_Y {_num(predictor.pose_scale[1])}"]
            if kinematic and predictor.pose_scale is not None
            else []
        ),
        "",
    ]
    body = [
        _array("DDK_A", predictor.A),  # (K, K)
        _array("DDK_B", predictor.B),  # (K, n)
        _array("DDK_STATE_CENTER", norm.state_center),
        _array("DDK_STATE_SCALE", norm.state_scale),
        _array("DDK_CONTROL_CENTER", norm.control_center),
        _array("DDK_CONTROL_SCALE", norm.control_scale),
        _array("DDK_INIT_START", np.zeros(cfg.m)),  # the parameters' start values (modelDescription.xml says the same)
        _array("DDK_INPUT_START", np.zeros(cfg.n)),
        # the actuators' lag coefficients a per control (ddk.input_lag; 0: the command as is)
        _array("DDK_INPUT_LAG", predictor.input_lag if predictor.input_lag is not None else np.zeros(cfg.n)),
    ]
    if cfg.readout == "modes":
        body.append(_array("DDK_MODES", net.modes.detach().double().numpy()))  # (m, K)
    widest = max(cfg.K, cfg.c * cfg.m)
    if net.encoder is not None:
        text, n_layers, w = _mlp("DDK_ENCODER", net.encoder)
        body += [text, f"#define DDK_ENCODER_LAYERS {n_layers}\n"]
        widest = max(widest, w)
    text, n_layers, w = _mlp("DDK_DECODER", net.decoder)
    body += [text, f"#define DDK_DECODER_LAYERS {n_layers}\n"]
    lines.append(f"#define DDK_MAX_WIDTH {max(widest, w)}")
    return "\n".join(lines) + "\n\n" + "\n".join(body)


def model_description(predictor: KoopmanPredictor, model_identifier: str, guid: str) -> str:
    """modelDescription.xml: outputs the states (value references 0..m-1), inputs the controls, parameters the initial state."""
    norm = predictor.normalisation
    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "2.0",
            "modelName": model_identifier,
            "guid": guid,
            "description": (
                f"{predictor.kind} Koopman vehicle model on a fixed {DT:g} s grid: outputs the state, inputs the controls (held over a step), "
                f"parameters the initial state; the encoder's history of c={predictor.config.c} frames starts as the initial state repeated"
            ),
            "generationTool": "ddk-vehicle (ddk.export.fmu)",
            "variableNamingConvention": "flat",
            "numberOfEventIndicators": "0",
        },
    )
    ET.SubElement(
        root,
        "CoSimulation",
        {
            "modelIdentifier": model_identifier,
            "canHandleVariableCommunicationStepSize": "false",
            "canInterpolateInputs": "false",
            "maxOutputDerivativeOrder": "0",
            "canGetAndSetFMUstate": "true",
            "canSerializeFMUstate": "true",
            "providesDirectionalDerivative": "false",
        },
    ).append(_source_files())
    cats = ET.SubElement(root, "LogCategories")
    ET.SubElement(cats, "Category", {"name": "logStatusError", "description": "refused calls and their reason"})
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0.0", "stopTime": "10.0", "stepSize": repr(DT)})
    variables = ET.SubElement(root, "ModelVariables")
    m, n = norm.m, norm.n

    def scalar(name: str, vr: int, attrs: dict[str, str], description: str, start: float | None) -> None:
        v = ET.SubElement(variables, "ScalarVariable", {"name": name, "valueReference": str(vr), "description": description, **attrs})
        ET.SubElement(v, "Real", {} if start is None else {"start": repr(start)})

    # The outputs change only at communication points (a map on the grid): discrete, computed from the parameters at start.
    for i, name in enumerate(norm.state_names):
        scalar(name, i, {"causality": "output", "variability": "discrete", "initial": "calculated"}, _STATE_DESCRIPTIONS.get(name, name), None)
    for j, name in enumerate(norm.control_names):
        scalar(name, m + j, {"causality": "input", "variability": "continuous"}, f"control {name}, held over each step", 0.0)
    for i, name in enumerate(norm.state_names):
        scalar(
            f"{name}_0",
            m + n + i,
            {"causality": "parameter", "variability": "fixed", "initial": "exact"},
            f"initial {_STATE_DESCRIPTIONS.get(name, name)}",
            0.0,
        )
    structure = ET.SubElement(root, "ModelStructure")
    outputs = ET.SubElement(structure, "Outputs")
    initial = ET.SubElement(structure, "InitialUnknowns")
    parameters = " ".join(str(m + n + i + 1) for i in range(m))  # 1-based indices into ModelVariables
    for i in range(m):
        # no direct feedthrough: the output after a step depends on the inputs held over it, not on their value now
        ET.SubElement(outputs, "Unknown", {"index": str(i + 1), "dependencies": ""})
        ET.SubElement(initial, "Unknown", {"index": str(i + 1), "dependencies": parameters})
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _source_files() -> ET.Element:
    files = ET.Element("SourceFiles")
    ET.SubElement(files, "File", {"name": TEMPLATE})
    return files


def fmu_sources(predictor: KoopmanPredictor, model_identifier: str) -> FmuSources:
    """The generated sources and model description; the GUID is a hash of them, so the same model gives the same FMU."""
    template = resources.files("ddk.export").joinpath("templates", TEMPLATE).read_text()
    draft = model_header(predictor, "") + template + model_description(predictor, model_identifier, "")
    guid = "{" + str(uuid.UUID(hashlib.sha256(draft.encode()).hexdigest()[:32])) + "}"
    return FmuSources(
        model_identifier=model_identifier,
        guid=guid,
        header=model_header(predictor, guid),
        template=template,
        model_description=model_description(predictor, model_identifier, guid),
    )


def _compiler() -> list[str]:
    cc = shlex.split(os.environ.get("CC", "gcc"))
    if not cc or shutil.which(cc[0]) is None:
        raise FmuBuildError(f"no C compiler {cc[0] if cc else '(CC is empty)'!r} on PATH: building an FMU compiles its C sources (set CC)")
    return cc


def _platform() -> tuple[str, str]:
    key = sys.platform if sys.platform in _PLATFORMS else ""
    if not key or platform.architecture()[0] != "64bit":
        raise FmuBuildError(f"building an FMU here ({sys.platform}, {platform.machine()}) is not supported: linux64 and darwin64 are")
    return _PLATFORMS[key]


def compile_library(sources: Path, library: Path) -> None:
    """Compile sources/ddk_fmu.c (with ddk_model.h beside it) into the shared library `library`."""
    cmd = [
        *_compiler(),
        "-std=c99",  # ISO C: no contraction into fused multiply-adds, so the rounding is the Python model's
        "-O3",  # vectorises the layers' loops over outputs (no reassociation: that needs -ffast-math, never given)
        "-fPIC",
        "-shared",
        "-I",
        str(fmi2_headers()),
        "-I",
        str(sources),
        str(sources / TEMPLATE),
        "-o",
        str(library),
        "-lm",
    ]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise FmuBuildError(f"{sources / TEMPLATE}: the C compiler failed ({' '.join(cmd)}): {done.stderr.strip()}")


def export_fmu(model_dir: Path, out: Path) -> Path:
    """Build the FMI 2.0 co-simulation FMU of the Koopman model in `model_dir` and write it to `out` (atomically); returns `out`.

    The modelIdentifier (and so the library's name) is `out`'s stem made a C identifier.
    """
    predictor = load(model_dir)  # refuses, in one line, a folder that is no intact Koopman model
    out = Path(out)
    folder, suffix = _platform()
    try:
        src = fmu_sources(predictor, _identifier(out.stem))
    except FmuBuildError as exc:
        raise FmuBuildError(f"{model_dir}: {exc}") from None  # the model folder the generator could not translate
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ddk-fmu-") as tmp:
        sources = Path(tmp) / "sources"
        sources.mkdir()
        (sources / TEMPLATE).write_text(src.template)
        (sources / MODEL_HEADER).write_text(src.header)
        library = Path(tmp) / f"{src.model_identifier}{suffix}"
        compile_library(sources, library)
        members = {
            "modelDescription.xml": src.model_description.encode(),
            f"sources/{TEMPLATE}": src.template.encode(),
            f"sources/{MODEL_HEADER}": src.header.encode(),
            f"binaries/{folder}/{library.name}": library.read_bytes(),
        }
        partial = out.with_name(f".{out.name}.partial")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, data in members.items():
                info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))  # fixed stamps: the same model, the same bytes
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, data)
        os.replace(partial, out)
    return out
