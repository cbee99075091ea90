"""EDMDc: extended dynamic mode decomposition with control, a fixed dictionary.

    z = [s_n, psi(s_n)],   z' = A z + B u_n,   s_n = first m entries of z

in normalised units (ddk.normalise). The dictionary is the state itself plus
a pykoop lifting function of the state: monomials up to `order`
(`PolynomialLiftingFn`) or radial basis functions (`RbfLiftingFn`, centres by
k-means), optionally a constant. Controls are not lifted, so they enter
linearly. [A B] is fitted by pykoop's `Edmd` (Tikhonov-regularised least
squares, `alpha`) on one-step pairs; multi-step prediction rolls out in the
lifted space without re-lifting (the Koopman model is linear).

For saving without pickle, the fitted dictionary is reduced to arrays
(monomial powers, or RBF centres and shape) and re-evaluated here in numpy;
`lift` equals pykoop's transform (tested).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ddk.baselines._io import check_inputs, read_config, read_normalisation, read_weights, write_config, write_weights
from ddk.errors import ConfigError, ModelFileError
from ddk.modelfile import CONFIG, WEIGHTS
from ddk.normalise import Normalisation
from ddk.predictor import Predictor, Spectral, Summarised

if TYPE_CHECKING:
    import pykoop  # untyped: its classes are Any to mypy

KIND = "edmdc"
FORMAT_VERSION = 1
LIFTS = ("state", "polynomial", "rbf")

# Same functions of the radius as pykoop's RbfLiftingFn, by name.
RBFS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "gaussian": lambda r: np.exp(-(r**2)),
    "exponential": lambda r: np.exp(-r),
    "inverse_quadratic": lambda r: 1 / (1 + r**2),
    "inverse_multiquadric": lambda r: 1 / np.sqrt(1 + r**2),
    "multiquadric": lambda r: np.sqrt(1 + r**2),
}


@dataclass(frozen=True)
class EdmdcConfig:
    lift: str = "polynomial"  # state | polynomial | rbf
    order: int = 2  # polynomial: highest monomial degree
    n_centers: int = 20  # rbf: number of k-means centres
    rbf: str = "gaussian"
    shape: float = 1.0  # rbf: r = shape * ||s_n - c||
    constant: bool = True  # add a constant 1 to the dictionary (affine terms such as drag offsets)
    alpha: float = 1e-3  # Tikhonov coefficient of pykoop's Edmd (on the un-averaged Gram matrix)
    seed: int = 0  # k-means centres

    def __post_init__(self) -> None:
        if self.lift not in LIFTS:
            raise ConfigError(f"lift must be one of {LIFTS}, got {self.lift!r}")
        if int(self.order) != self.order or self.order < 1:
            raise ConfigError(f"order must be an integer >= 1, got {self.order}")
        if int(self.n_centers) != self.n_centers or self.n_centers < 1:
            raise ConfigError(f"n_centers must be an integer >= 1, got {self.n_centers}")
        if self.rbf not in RBFS:
            raise ConfigError(f"rbf must be one of {sorted(RBFS)}, got {self.rbf!r}")
        if not self.shape > 0:
            raise ConfigError(f"shape must be positive, got {self.shape}")
        if not self.alpha >= 0:
            raise ConfigError(f"alpha must be >= 0, got {self.alpha}")


@dataclass(frozen=True)
class Dictionary:
    """The fitted lift as arrays: z = [s, monomials(powers) | rbf(centers), (1)]."""

    lift: str
    m: int
    powers: np.ndarray  # (P, m) integer exponents of the monomials after s (P = 0 unless polynomial)
    centers: np.ndarray  # (C, m) RBF centres (C = 0 unless rbf)
    rbf: str
    shape: float
    constant: bool

    @property
    def size(self) -> int:
        return self.m + len(self.powers) + len(self.centers) + int(self.constant)

    def __call__(self, s: np.ndarray) -> np.ndarray:
        """(..., m) normalised states -> (..., K) lifted."""
        parts = [s]
        if len(self.powers):
            parts.append(np.prod(s[..., None, :] ** self.powers, axis=-1))
        if len(self.centers):
            radius = self.shape * np.linalg.norm(s[..., None, :] - self.centers, axis=-1)
            parts.append(RBFS[self.rbf](radius))
        if self.constant:
            parts.append(np.ones(s.shape[:-1] + (1,)))
        return np.concatenate(parts, axis=-1)


def make_lifting(config: EdmdcConfig) -> pykoop.SplitPipeline:
    """The pykoop lifting for `config`: state-only lifting functions, inputs passed through."""
    import pykoop
    import sklearn.cluster

    state_fns: list = []
    if config.lift == "polynomial":
        state_fns.append(("poly", pykoop.PolynomialLiftingFn(order=config.order)))
    elif config.lift == "rbf":
        centers = pykoop.ClusterCenters(estimator=sklearn.cluster.KMeans(n_clusters=config.n_centers, random_state=config.seed, n_init=1))
        state_fns.append(("rbf", pykoop.RbfLiftingFn(rbf=config.rbf, centers=centers, shape=config.shape)))
    if config.constant:
        state_fns.append(("const", pykoop.ConstantLiftingFn()))
    return pykoop.SplitPipeline(lifting_functions_state=state_fns or None)


def dictionary_of(split: pykoop.SplitPipeline, config: EdmdcConfig, m: int) -> Dictionary:
    """Read the fitted pykoop lifting functions (a fitted SplitPipeline) back as arrays."""
    fitted = dict(split.lifting_functions_state_ or [])
    powers = np.zeros((0, m))
    centers = np.zeros((0, m))
    if "poly" in fitted:
        poly = fitted["poly"]
        ordered = poly.transformer_.powers_[poly.transform_order_]
        powers = ordered[m:].astype(np.float64)  # the first m are the state itself
        if not np.array_equal(ordered[:m], np.eye(m)):
            raise RuntimeError("pykoop polynomial lift no longer starts with the state")
    if "rbf" in fitted:
        rbf = fitted["rbf"]
        if rbf.offset_ != 0:
            raise RuntimeError(f"unexpected RBF offset {rbf.offset_}")
        centers = np.asarray(rbf.centers_.centers_, dtype=np.float64)
    return Dictionary(config.lift, m, powers, centers, config.rbf, float(config.shape), config.constant)


class Edmdc(Predictor, Spectral, Summarised):  # A, B but no encoder: not a LatentLinearModel
    kind: str = KIND

    def __init__(
        self, A: np.ndarray, B: np.ndarray, dictionary: Dictionary, normalisation: Normalisation, config: EdmdcConfig, summary: dict | None = None
    ) -> None:
        K = dictionary.size
        if A.shape != (K, K) or B.shape != (K, normalisation.n) or dictionary.m != normalisation.m:
            raise ValueError(f"inconsistent shapes A {A.shape}, B {B.shape}, K {K}, m {normalisation.m}")
        self.A, self.B = A, B  # (K, K), (K, n)
        self.dictionary = dictionary
        self.normalisation = normalisation
        self.config = config
        self.summary = dict(summary or {})

    @property
    def history(self) -> int:
        return 1

    @property
    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of the Koopman matrix A (discrete time, one step)."""
        return np.linalg.eigvals(self.A)

    def rollout_normalised(self, s0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """s0 (B, m), u (B, H, n) normalised -> (B, H+1, m) normalised, decoded from z."""
        z = self.dictionary(s0)  # (B, K)
        Bu = u @ self.B.T  # (B, H, K)
        m = self.dictionary.m
        out = np.empty((s0.shape[0], u.shape[1] + 1, m))
        out[:, 0] = s0  # the state is part of z, so step 0 reconstructs exactly
        for k in range(u.shape[1]):
            z = z @ self.A.T + Bu[:, k]
            out[:, k + 1] = z[:, :m]
        return out

    def predict(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        s0, controls = check_inputs(states, controls, self.normalisation.m, self.normalisation.n)
        nz = self.normalisation
        out = self.rollout_normalised(nz.normalise_state(s0), nz.normalise_control(controls))
        return nz.denormalise_state(out)

    def save(self, directory: Path) -> None:
        directory = Path(directory)
        eig = self.eigenvalues
        write_weights(directory, {"A": self.A, "B": self.B, "powers": self.dictionary.powers, "centers": self.dictionary.centers})
        write_config(
            directory,
            {
                "kind": KIND,
                "format_version": FORMAT_VERSION,
                "config": dataclasses.asdict(self.config),
                "dictionary_size": self.dictionary.size,
                "n_powers": len(self.dictionary.powers),
                "n_centers": len(self.dictionary.centers),
                "normalisation": self.normalisation.to_dict(),
                "eigenvalues": {"real": eig.real.tolist(), "imag": eig.imag.tolist(), "modulus": np.abs(eig).tolist()},
                "training": self.summary,
            },
        )


def fit(states: np.ndarray, controls: np.ndarray, normalisation: Normalisation, config: EdmdcConfig) -> Edmdc:
    """Fit on windows: states (W, L+1, m) physical in each window's vehicle frame, controls (W, L, n).

    Pairs are taken within windows only (no pair spans two windows or frames).
    """
    states = np.asarray(states, dtype=np.float64)
    controls = np.asarray(controls, dtype=np.float64)
    W, L1, m = states.shape
    if W < 1 or L1 < 2 or controls.shape != (W, L1 - 1, normalisation.n) or m != normalisation.m:
        raise ValueError(f"need states (W, L+1, {normalisation.m}) and controls (W, L, {normalisation.n}), got {states.shape} and {controls.shape}")
    t0 = time.perf_counter()
    s_n = normalisation.normalise_state(states)
    u_n = normalisation.normalise_control(controls)
    n = normalisation.n
    # The lift is episode independent, so pairs are formed here and pykoop sees one flat matrix:
    # its per-episode bookkeeping costs seconds per thousand windows.
    now = np.concatenate([s_n[:, :-1], u_n], axis=2).reshape(-1, m + n)  # (N, m + n)
    nxt = np.concatenate([s_n[:, 1:], np.zeros_like(u_n)], axis=2).reshape(-1, m + n)
    lifting = make_lifting(config).fit(now, n_inputs=n, episode_feature=False)
    dictionary = dictionary_of(lifting, config, m)
    K = dictionary.size
    psi = lifting.transform(now)  # (N, K + n): [z, u]
    theta = lifting.transform(nxt)[:, :K]  # (N, K): z'
    import pykoop

    regressor = pykoop.Edmd(alpha=config.alpha).fit(psi, theta, n_inputs=n, episode_feature=False)
    coef = regressor.coef_  # (K + n, K): z' = [z, u] @ coef
    if coef.shape != (K + n, K):
        raise RuntimeError(f"pykoop coefficient shape {coef.shape}, expected {(K + n, K)}")
    A, B = coef[:K].T.copy(), coef[K:].T.copy()
    fit_s = time.perf_counter() - t0
    model = Edmdc(A, B, dictionary, normalisation, config)
    # One-step error on the training pairs, normalised units, per state channel.
    one = model.rollout_normalised(s_n[:, :-1].reshape(-1, m), u_n.reshape(-1, 1, normalisation.n))[:, 1]
    rmse = np.sqrt(np.mean((one - s_n[:, 1:].reshape(-1, m)) ** 2, axis=0))
    model.summary = {
        "windows": int(W),
        "pairs": int(W * (L1 - 1)),
        "dictionary_size": int(K),
        "one_step_rmse_normalised": dict(zip(normalisation.state_names, rmse.tolist())),
        "max_eigenvalue_modulus": float(np.abs(model.eigenvalues).max()),
        "fit_seconds": fit_s,
    }
    return model


def load(directory: Path) -> Edmdc:
    directory = Path(directory)
    cfg = read_config(directory, KIND, FORMAT_VERSION)
    where = directory / CONFIG
    nz = read_normalisation(directory, cfg)
    try:
        config = EdmdcConfig(**cfg["config"])
        K, P, C = int(cfg["dictionary_size"]), int(cfg["n_powers"]), int(cfg["n_centers"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(where, f"bad EDMDc config ({exc})") from None
    if K != nz.m + P + C + int(config.constant):
        raise ModelFileError(where, f"dictionary_size {K} does not match m + n_powers + n_centers + constant")
    w = read_weights(directory, {"A": (K, K), "B": (K, nz.n), "powers": (P, nz.m), "centers": (C, nz.m)})
    if np.any(w["powers"] != np.round(w["powers"])) or np.any(w["powers"] < 0):
        raise ModelFileError(directory / WEIGHTS, "monomial powers must be non-negative integers")
    dictionary = Dictionary(config.lift, nz.m, w["powers"], w["centers"], config.rbf, float(config.shape), config.constant)
    return Edmdc(w["A"], w["B"], dictionary, nz, config, cfg.get("training"))
