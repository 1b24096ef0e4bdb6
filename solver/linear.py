"""Linear time-invariant analyses of the 14-DOF model: modes, Campbell diagram, frequency
response to transmission-error excitation, and single- vs multi-point comparison
(docs/formulation.md §4).

All entry functions take a :class:`~solver.model.HypoidModel` built from time-averaged mesh
parameters and return frozen result objects holding SI arrays. Complex amplitudes X̂ mean
x(t) = Re{X̂ e^{iωt}}.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
import scipy.linalg
from scipy.optimize import linear_sum_assignment

from solver.design import Design
from solver.errors import SolverInputError
from solver.mesh_params import MeanMesh
from solver.model import (
    DOF_LABELS,
    N_DOF,
    TH_GX,
    TH_GY,
    TH_GZ,
    TH_PX,
    TH_PY,
    TH_PZ,
    HypoidModel,
    build_model,
    undamped_modes,
)
from solver.readonly import freeze_fields

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
Excitation = Literal["unit", "loaded_te"]

#: A mode whose natural frequency is below this fraction of the highest one is the rigid mode.
RIGID_MODE_TOLERANCE = 1e-6
#: A mode is a tilting mode when a body's tilt holds at least this share of its kinetic energy.
TILT_ENERGY_SHARE = 0.1
#: |whirl ratio| below this is reported as no whirl (planar mode).
WHIRL_TOLERANCE = 1e-6


# --------------------------------------------------------------------------------------------
# Undamped modes
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ModalResult:
    """Undamped, non-gyroscopic modes of (K, M), ascending.

    Attributes
    ----------
    natural_frequencies_hz : ndarray, shape (14,), Hz
        f_r, ascending; f_0 = 0 is the rigid drivetrain mode (round-off is reported as 0).
    shapes : ndarray, shape (14, 14)
        Mass-normalised mode shapes φ_r as columns [dof, mode] (ΦᵀMΦ = I), m/√kg and rad/√kg·m²
        units; the largest-magnitude entry of each column is positive.
    mesh_energy_fraction : ndarray, shape (14,)
        η_r = Σ_j k̄_j (h̃_jᵀφ_r)² / (φ_rᵀ K φ_r), dimensionless; 0 for a rigid (0 Hz) mode.
    mesh_energy_fraction_per_interface : ndarray, shape (n_if, 14)
        The terms of η_r per interface j.
    kinetic_energy_fraction : ndarray, shape (14, 14)
        M_ii φ_ir² [dof, mode]; each column sums to 1.
    dominant_dof : tuple of str, length 14
        Label (``solver.model.DOF_LABELS``) of the DOF with the largest kinetic energy share.
    """

    natural_frequencies_hz: FloatArray
    shapes: FloatArray
    mesh_energy_fraction: FloatArray
    mesh_energy_fraction_per_interface: FloatArray
    kinetic_energy_fraction: FloatArray
    dominant_dof: tuple[str, ...]

    def __post_init__(self) -> None:
        freeze_fields(
            self,
            (
                "natural_frequencies_hz",
                "shapes",
                "mesh_energy_fraction",
                "mesh_energy_fraction_per_interface",
                "kinetic_energy_fraction",
            ),
        )
        if self.shapes.shape != (N_DOF, N_DOF) or len(self.dominant_dof) != N_DOF:
            raise ValueError(f"ModalResult.shapes must be (14, 14), got {self.shapes.shape}")

    @property
    def angular_frequencies(self) -> FloatArray:
        """ω_r = 2π f_r, shape (14,), rad/s."""
        return 2.0 * np.pi * self.natural_frequencies_hz


def _undamped(model: HypoidModel) -> tuple[FloatArray, FloatArray]:
    """(ω_r (14,) rad/s, mass-normalised Φ (14, 14) with each column's largest entry > 0)."""
    omega, phi = undamped_modes(model.K, model.M)
    peak = phi[np.argmax(np.abs(phi), axis=0), np.arange(N_DOF)]
    return omega, phi * np.sign(peak)


def modes(model: HypoidModel, pinion_speed: float = 0.0) -> ModalResult:
    """Undamped non-gyroscopic natural frequencies and mode shapes, ``eigh(K, M)``.

    Mode 0 is the rigid drivetrain rotation (the model has no torsional spring to ground). For
    a single point, or for pairs sharing one ratio λ_gz/λ_pz (conjugate data), it is singular and
    reported as exactly 0 Hz with η_0 = 0; pairs with differing ratios give it a genuine small
    stiffness, which is reported as computed (see :func:`solver.model.undamped_modes`).

    Parameters
    ----------
    model : HypoidModel
    pinion_speed : float, default 0.0
        Ω_p, rad/s. Only 0 is accepted: these modes are non-gyroscopic; use :func:`campbell`
        for speed-dependent (gyroscopic, damped) modes.

    Returns
    -------
    ModalResult

    Raises
    ------
    SolverInputError
        If ``pinion_speed`` is not 0.

    Examples
    --------
    >>> from solver.reference import reference_design
    >>> from solver.mesh_params import constant_mesh
    >>> d = reference_design()
    >>> r = modes(build_model(d, constant_mesh(d)))
    >>> float(r.natural_frequencies_hz[0]), r.dominant_dof[0]
    (0.0, 'theta_L')
    >>> round(float(r.natural_frequencies_hz[1]), 1)
    67.3
    """
    if pinion_speed != 0.0:
        raise SolverInputError(
            f"pinion_speed: undamped modes are non-gyroscopic, use campbell() for "
            f"Ω_p = {pinion_speed} rad/s"
        )
    omega, phi = _undamped(model)
    per_if = model.mesh_stiffness[:, None] * (model.h_tilde @ phi) ** 2
    elastic = omega > 0.0
    per_if[:, elastic] /= omega[elastic] ** 2
    per_if[:, ~elastic] = 0.0
    kinetic = np.diag(model.M)[:, None] * phi**2
    return ModalResult(
        natural_frequencies_hz=omega / (2.0 * np.pi),
        shapes=phi,
        mesh_energy_fraction=per_if.sum(axis=0),
        mesh_energy_fraction_per_interface=per_if,
        kinetic_energy_fraction=kinetic,
        dominant_dof=tuple(DOF_LABELS[i] for i in np.argmax(kinetic, axis=0)),
    )


# --------------------------------------------------------------------------------------------
# Damped gyroscopic modes (Campbell)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CampbellResult:
    """Damped gyroscopic modes against pinion speed, tracked from speed to speed.

    Column r follows one mode: at the first speed the columns are in ascending natural frequency;
    at later speeds each mode is matched to its predecessor by mass-weighted MAC (and frequency
    closeness), so crossing branches keep their columns.

    Attributes
    ----------
    pinion_speeds : ndarray, shape (n_speed,), rad/s
    eigenvalues : ndarray of complex, shape (n_speed, 14), 1/s
        One state-space eigenvalue s per mode (Im s > 0); 0 for the rigid mode. For an
        overdamped mode with real roots s₁ < s₂ it is s₂ (real roots are paired in sorted
        order).
    natural_frequencies_hz : ndarray, shape (n_speed, 14), Hz
        ω_n/2π with ω_n = √(s₁ s₂) (= |s| for a complex pair).
    damped_frequencies_hz : ndarray, shape (n_speed, 14), Hz
        Im s / 2π.
    damping_ratios : ndarray, shape (n_speed, 14)
        ζ = −(s₁ + s₂) / (2 ω_n) (= −Re s/|s| for a complex pair); 0 for the rigid mode.
    whirl : ndarray of int, shape (n_speed, 14)
        +1 forward, −1 backward whirl of the tilting body with the most tilt kinetic energy
        (precession of (θ_x, θ_y) in the sense of the spin, +Z_l); 0 for modes that are not
        tilting modes or whose tilt is planar.
    shapes : ndarray of complex, shape (n_speed, 14, 14)
        Displacement part of the eigenvectors [speed, dof, mode], unit mass-weighted norm.
    """

    pinion_speeds: FloatArray
    eigenvalues: ComplexArray
    natural_frequencies_hz: FloatArray
    damped_frequencies_hz: FloatArray
    damping_ratios: FloatArray
    whirl: IntArray
    shapes: ComplexArray

    def __post_init__(self) -> None:
        freeze_fields(
            self,
            ("pinion_speeds", "natural_frequencies_hz", "damped_frequencies_hz", "damping_ratios"),
        )
        freeze_fields(self, ("eigenvalues", "shapes"), np.complex128)
        freeze_fields(self, ("whirl",), np.int64)
        n = self.pinion_speeds.shape[0]
        if self.eigenvalues.shape != (n, N_DOF) or self.shapes.shape != (n, N_DOF, N_DOF):
            raise ValueError("CampbellResult arrays must be (n_speed, 14) and (n_speed, 14, 14)")


@dataclass(frozen=True)
class _SpeedModes:
    """Modes at one speed: s (14,), ω_n (14,), ζ (14,), shapes (14, 14) [dof, mode]."""

    s: ComplexArray
    omega_n: FloatArray
    zeta: FloatArray
    shapes: ComplexArray


def _state_eigen(model: HypoidModel, damping: FloatArray) -> _SpeedModes:
    """Eigenvalues of [[0, I], [−M⁻¹K, −M⁻¹D]] grouped into 14 modes, ascending ω_n."""
    m_inv = 1.0 / np.diag(model.M)
    a = np.block(
        [
            [np.zeros((N_DOF, N_DOF)), np.eye(N_DOF)],
            [-m_inv[:, None] * model.K, -m_inv[:, None] * damping],
        ]
    )
    w, v = scipy.linalg.eig(a)
    tol = 1e-9 * np.max(np.abs(w))
    cplx = np.flatnonzero(w.imag > tol)
    real = np.flatnonzero(np.abs(w.imag) <= tol)
    real = real[np.argsort(w[real].real)]
    first, second = real[0::2], real[1::2]
    s1 = np.concatenate([w[cplx], w[first].real])
    s2 = np.concatenate([np.conj(w[cplx]), w[second].real])
    omega_n = np.sqrt(np.abs(s1 * s2).real)
    with np.errstate(divide="ignore", invalid="ignore"):
        zeta = np.where(omega_n > 0.0, -(s1 + s2).real / (2.0 * omega_n), 0.0)
    s = np.concatenate([w[cplx], w[second].real + 0j])
    rigid = omega_n < RIGID_MODE_TOLERANCE * np.max(omega_n)
    omega_n[rigid], zeta[rigid], s[rigid] = 0.0, 0.0, 0.0
    shapes = v[:N_DOF, np.concatenate([cplx, first])]
    shapes = shapes / np.sqrt(np.einsum("ir,i,ir->r", shapes.conj(), np.diag(model.M), shapes).real)
    order = np.argsort(omega_n)
    return _SpeedModes(s[order], omega_n[order], zeta[order], shapes[:, order])


def _whirl(model: HypoidModel, shapes: ComplexArray) -> IntArray:
    """Whirl direction (+1, −1, 0) per mode, shape (14,), from the dominant tilting body."""
    mass = np.diag(model.M)
    total = np.einsum("ir,i,ir->r", shapes.conj(), mass, shapes).real
    out = np.zeros(shapes.shape[1], dtype=np.int64)
    pairs = np.array([(TH_PX, TH_PY), (TH_GX, TH_GY)])
    a, b = shapes[pairs[:, 0]], shapes[pairs[:, 1]]
    tilt = mass[pairs[:, 0], None] * np.abs(a) ** 2 + mass[pairs[:, 1], None] * np.abs(b) ** 2
    body = np.argmax(tilt, axis=0)
    cols = np.arange(shapes.shape[1])
    a, b = a[body, cols], b[body, cols]
    ratio = 2.0 * (a * b.conj()).imag / (np.abs(a) ** 2 + np.abs(b) ** 2 + 1e-300)
    tilting = tilt[body, cols] >= TILT_ENERGY_SHARE * total
    out[tilting & (ratio > WHIRL_TOLERANCE)] = 1
    out[tilting & (ratio < -WHIRL_TOLERANCE)] = -1
    return out


def _match(model: HypoidModel, prev: _SpeedModes, cur: _SpeedModes) -> IntArray:
    """Column order of ``cur`` that follows the modes of ``prev`` (Hungarian on 1 − MAC + Δω)."""
    mass = np.diag(model.M)
    mac = np.abs(np.einsum("ir,i,is->rs", prev.shapes.conj(), mass, cur.shapes)) ** 2
    scale = prev.omega_n[:, None] + cur.omega_n[None, :] + 1e-12
    cost = (1.0 - mac) + np.abs(prev.omega_n[:, None] - cur.omega_n[None, :]) / scale
    _, cols = linear_sum_assignment(cost)
    return np.asarray(cols, dtype=np.int64)


def campbell(
    model: HypoidModel, pinion_speeds: npt.ArrayLike, *, gyroscopic: bool = True
) -> CampbellResult:
    """Damped gyroscopic eigenvalues against pinion speed (docs/formulation.md §4.2, §7.16).

    Solves the state-space eigenproblem of [[0, I], [−M⁻¹K, −M⁻¹(C + G(Ω_p))]] at each speed,
    with the gear at Ω_g = Ω_p N_p/N_g.

    Parameters
    ----------
    model : HypoidModel
    pinion_speeds : array_like, shape (n_speed,), rad/s
        Pinion speeds Ω_p, finite; tracking follows their order.
    gyroscopic : bool, default True
        Include G(Ω_p); without it the result does not depend on speed.

    Returns
    -------
    CampbellResult

    Raises
    ------
    SolverInputError
        If ``pinion_speeds`` is not a non-empty finite 1-D array.

    Examples
    --------
    >>> from solver.reference import reference_design
    >>> from solver.mesh_params import constant_mesh
    >>> d = reference_design()
    >>> c = campbell(build_model(d, constant_mesh(d)), [0.0, 1000.0])
    >>> c.natural_frequencies_hz.shape
    (2, 14)
    """
    speeds = _vector(pinion_speeds, "pinion_speeds")
    g1 = model.gyroscopic(1.0) if gyroscopic else np.zeros((N_DOF, N_DOF))
    found: list[_SpeedModes] = []
    for speed in speeds:
        cur = _state_eigen(model, model.C + speed * g1)
        if found:
            cols = _match(model, found[-1], cur)
            cur = _SpeedModes(cur.s[cols], cur.omega_n[cols], cur.zeta[cols], cur.shapes[:, cols])
        found.append(cur)
    s = np.array([f.s for f in found])
    shapes = np.array([f.shapes for f in found])
    return CampbellResult(
        pinion_speeds=speeds,
        eigenvalues=s,
        natural_frequencies_hz=np.array([f.omega_n for f in found]) / (2.0 * np.pi),
        damped_frequencies_hz=s.imag / (2.0 * np.pi),
        damping_ratios=np.array([f.zeta for f in found]),
        whirl=np.array([_whirl(model, f.shapes) for f in found]),
        shapes=shapes,
    )


def _vector(values: npt.ArrayLike, name: str, minimum: float | None = None) -> FloatArray:
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise SolverInputError(f"{name}: must be a non-empty finite 1-D array, got {arr!r}")
    if minimum is not None and np.any(arr < minimum):
        raise SolverInputError(f"{name}: must be ≥ {minimum}, got min {arr.min()}")
    return arr


# --------------------------------------------------------------------------------------------
# Frequency response
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class FrequencyResponse:
    """Steady-state harmonic response to TE excitation at n·f_m (docs/formulation.md §4.3).

    Attributes
    ----------
    mesh_frequencies_hz : ndarray, shape (n_freq,), Hz
        Mesh frequencies f_m; the pinion speed inside G is Ω_p = 2π f_m / N_p.
    excitation_frequencies_hz : ndarray, shape (n_freq,), Hz
        n f_m, the frequency of the excitation and of every response amplitude.
    harmonic : int
        Mesh harmonic n.
    te : ndarray of complex, shape (n_if,), m
        Ê_j, the TE amplitude along each L̄_j.
    displacement : ndarray of complex, shape (n_freq, 14), m and rad
        Q̂.
    dte : ndarray of complex, shape (n_freq, n_if), m
        Translational DTE per interface, h̃_jᵀQ̂.
    mesh_force : ndarray of complex, shape (n_freq, n_if), N
        F̂_j = (k̄_j + iω c̄_j)(h̃_jᵀQ̂ − Ê_j).
    net_force : ndarray of complex, shape (n_freq, 3), N
        F̂_net = Σ_j F̂_j L̄_j, global frame.
    net_force_loa : ndarray of complex, shape (n_freq,), N
        L̄ · F̂_net along the stiffness-weighted mean line of action ``line_of_action``.
    angular_dte : ndarray of complex, shape (n_freq,), rad
        Gear-referred angular DTE (N_p/N_g) θ̂_pz − θ̂_gz.
    line_of_action : ndarray, shape (3,)
        The unit mean line of action L̄ used for ``net_force_loa``.
    """

    mesh_frequencies_hz: FloatArray
    excitation_frequencies_hz: FloatArray
    harmonic: int
    te: ComplexArray
    displacement: ComplexArray
    dte: ComplexArray
    mesh_force: ComplexArray
    net_force: ComplexArray
    net_force_loa: ComplexArray
    angular_dte: ComplexArray
    line_of_action: FloatArray

    def __post_init__(self) -> None:
        freeze_fields(self, ("mesh_frequencies_hz", "excitation_frequencies_hz", "line_of_action"))
        freeze_fields(
            self,
            (
                "te",
                "displacement",
                "dte",
                "mesh_force",
                "net_force",
                "net_force_loa",
                "angular_dte",
            ),
            np.complex128,
        )
        n, n_if = self.mesh_frequencies_hz.shape[0], self.te.shape[0]
        expected = {
            "displacement": (n, N_DOF),
            "dte": (n, n_if),
            "mesh_force": (n, n_if),
            "net_force": (n, 3),
            "net_force_loa": (n,),
            "angular_dte": (n,),
        }
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"FrequencyResponse.{name} must have shape {shape}")


def _te_amplitudes(
    model: HypoidModel, excitation: str, te_amplitude: float | None, harmonic: int
) -> ComplexArray:
    """Ê_j, shape (n_if,), m: the same angular TE projected on each interface (λ̄_gz,j Δθ̂)."""
    lam_g = model.mesh.h_gear[:, 5]
    if excitation == "unit":
        a = (
            model.design.operating.transmission_error_amplitude
            if te_amplitude is None
            else te_amplitude
        )
        return np.asarray(lam_g * (a / model.lambda_gz_mean), dtype=np.complex128)
    if excitation == "loaded_te":
        harmonics = model.mesh.te_harmonics
        if harmonic >= harmonics.shape[0]:
            raise SolverInputError(
                f"mesh.te_harmonics: has {harmonics.shape[0]} coefficients, harmonic "
                f"{harmonic} was asked for (a constant mesh has none; use excitation='unit')"
            )
        return np.asarray(lam_g * harmonics[harmonic], dtype=np.complex128)
    raise SolverInputError(f"excitation: must be 'unit' or 'loaded_te', got {excitation!r}")


def frequency_response(
    model: HypoidModel,
    mesh_frequencies_hz: npt.ArrayLike,
    *,
    excitation: Excitation = "unit",
    te_amplitude: float | None = None,
    harmonic: int = 1,
    gyroscopic: bool = True,
) -> FrequencyResponse:
    """Complex receptance response to harmonic TE excitation (docs/formulation.md §4.3).

    Z(ω) = K − ω²M + iω(C + G(Ω_p)), Q̂ = Z⁻¹ Σ_j h̃_j (k̄_j + iω c̄_j) Ê_j, with ω = 2π n f_m
    and Ω_p = 2π f_m / N_p, solved for all frequencies at once.

    Parameters
    ----------
    model : HypoidModel
    mesh_frequencies_hz : array_like, shape (n_freq,), Hz
        Mesh frequencies f_m ≥ 0.
    excitation : {"unit", "loaded_te"}
        ``"unit"``: Ê_j = λ̄_gz,j a / λ̄_gz,ref with a = ``te_amplitude`` (default
        ``design.operating.transmission_error_amplitude``, m) and λ̄_gz,ref the stiffness-weighted
        mean λ_gz, so a single point gets exactly a and all interfaces share one angular TE.
        ``"loaded_te"``: Ê_j = λ̄_gz,j · ``mesh.te_harmonics[harmonic]`` (the LTCA loaded TE).
    te_amplitude : float, optional
        a, m (``"unit"`` only).
    harmonic : int, default 1
        Mesh harmonic n ≥ 1.
    gyroscopic : bool, default True
        Include G(Ω_p).

    Returns
    -------
    FrequencyResponse

    Raises
    ------
    SolverInputError
        On bad frequencies, harmonic or excitation, or missing TE harmonics for ``"loaded_te"``.

    Examples
    --------
    >>> from solver.reference import reference_design
    >>> from solver.mesh_params import constant_mesh
    >>> d = reference_design()
    >>> r = frequency_response(build_model(d, constant_mesh(d)), [10.0])
    >>> round(float(abs(r.dte[0, 0])) * 1e6, 2)  # well below resonance the DTE follows the TE
    1.0
    """
    freqs = _vector(mesh_frequencies_hz, "mesh_frequencies_hz", minimum=0.0)
    if isinstance(harmonic, bool) or not isinstance(harmonic, int | np.integer) or harmonic < 1:
        raise SolverInputError(f"harmonic: must be an integer ≥ 1, got {harmonic!r}")
    harmonic = int(harmonic)
    if excitation != "unit" and te_amplitude is not None:
        raise SolverInputError("te_amplitude: only used with excitation='unit'")
    te = _te_amplitudes(model, excitation, te_amplitude, harmonic)
    omega = 2.0 * np.pi * harmonic * freqs
    g1 = model.gyroscopic(1.0) if gyroscopic else np.zeros((N_DOF, N_DOF))
    damping = model.C + model.mesh_frequency_to_pinion_speed(freqs)[:, None, None] * g1
    z = model.K - omega[:, None, None] ** 2 * model.M + 1j * omega[:, None, None] * damping
    impedance = model.mesh_stiffness + 1j * omega[:, None] * model.mesh_damping  # (n_freq, n_if)
    rhs = (impedance * te) @ model.h_tilde
    q = np.asarray(np.linalg.solve(z, rhs[..., None])[..., 0], dtype=np.complex128)
    dte = q @ model.h_tilde.T
    force = impedance * (dte - te)
    net = force @ model.mesh.line_of_action
    loa = model.mean_line_of_action
    return FrequencyResponse(
        mesh_frequencies_hz=freqs,
        excitation_frequencies_hz=harmonic * freqs,
        harmonic=harmonic,
        te=te,
        displacement=q,
        dte=dte,
        mesh_force=force,
        net_force=net,
        net_force_loa=net @ loa,
        angular_dte=model.speed_ratio * q[:, TH_PZ] - q[:, TH_GZ],
        line_of_action=loa,
    )


# --------------------------------------------------------------------------------------------
# Contact-loss predictor and model comparison
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ContactLossBand:
    """LTI predictor of contact loss, {f : |L̄·F̂_net(f)| ≥ F̄} (docs/formulation.md §5.3).

    Attributes
    ----------
    mesh_frequencies_hz : ndarray, shape (n_freq,), Hz
    mask : ndarray of bool, shape (n_freq,)
        True where the dynamic net mesh force amplitude reaches the mean force.
    mean_force : float, N
        F̄.
    intervals : tuple of (float, float)
        (first, last) sampled mesh frequency of each contiguous run of ``mask``, Hz.
    """

    mesh_frequencies_hz: FloatArray
    mask: BoolArray
    mean_force: float
    intervals: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        freeze_fields(self, ("mesh_frequencies_hz",))
        freeze_fields(self, ("mask",), np.bool_)


def contact_loss_band(freq_response: FrequencyResponse, mean_force: float) -> ContactLossBand:
    """Mesh frequencies where the linear dynamic net mesh force reaches the mean force.

    For a harmonic response the elastic mesh force k(x̄ + x̂ cos ωt) first reaches zero when its
    amplitude equals F̄, so contact loss is predicted where |L̄·F̂_net| ≥ F̄ (the net force along
    the mean line of action; for a single point this is |F̂|).

    Parameters
    ----------
    freq_response : FrequencyResponse
    mean_force : float
        Mean mesh force F̄ > 0, N (e.g. ``static_equilibrium(model).total_mesh_force``).

    Returns
    -------
    ContactLossBand

    Raises
    ------
    SolverInputError
        If ``mean_force`` is not positive and finite.
    """
    if not (np.isfinite(mean_force) and mean_force > 0.0):
        raise SolverInputError(f"mean_force: must be positive and finite, got {mean_force!r}")
    f = freq_response.mesh_frequencies_hz
    mask = np.abs(freq_response.net_force_loa) >= mean_force
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    intervals = tuple(
        (float(f[a]), float(f[b - 1])) for a, b in zip(edges[::2], edges[1::2], strict=True)
    )
    return ContactLossBand(
        mesh_frequencies_hz=f, mask=mask, mean_force=float(mean_force), intervals=intervals
    )


@dataclass(frozen=True, eq=False)
class ModelComparison:
    """Single-point vs multi-point LTI response (docs/formulation.md §7.15).

    Attributes
    ----------
    single, multi : FrequencyResponse
        Unit-TE responses of the two models.
    angular_dte_difference : ndarray, shape (n_freq,)
        |θ̂_d,multi − θ̂_d,single| / |θ̂_d,single| of the gear-referred angular DTE.
    net_force_difference : ndarray, shape (n_freq,)
        |L_sp·F̂_net,multi − F̂_single| / |F̂_single|, net force along the single-point LOA.
    max_angular_dte_difference, max_net_force_difference : float
        max_f |multi − single| / max_f |single| of the same quantities (peak-normalised).
    stiffness_difference : ndarray, shape (14, 14)
        Σ_j k̄_j h̃_j h̃_jᵀ − k̄ h̃ h̃ᵀ (multi minus single K_mesh), SI mixed units.
    stiffness_difference_norm : float
        Frobenius norm of ``stiffness_difference`` (SI mixed units).
    stiffness_difference_relative : float
        ‖M^-½ ΔK M^-½‖₂ / ‖M^-½ K_mesh,single M^-½‖₂, dimensionless and unit-independent.
    """

    single: FrequencyResponse
    multi: FrequencyResponse
    angular_dte_difference: FloatArray
    net_force_difference: FloatArray
    max_angular_dte_difference: float
    max_net_force_difference: float
    stiffness_difference: FloatArray
    stiffness_difference_norm: float
    stiffness_difference_relative: float

    def __post_init__(self) -> None:
        freeze_fields(self, ("angular_dte_difference", "net_force_difference",
                             "stiffness_difference"))


def _differences(multi: ComplexArray, single: ComplexArray) -> tuple[FloatArray, float]:
    diff = np.abs(multi - single)
    return diff / np.abs(single), float(np.max(diff) / np.max(np.abs(single)))


def compare_models(
    design: Design, single: MeanMesh, multi: MeanMesh, freqs: npt.ArrayLike
) -> ModelComparison:
    """Compare the unit-TE LTI response of single- and multi-point meshes of one design.

    Both models get the same TE amplitude a (``design.operating.transmission_error_amplitude``)
    as one angular TE projected on each interface (``excitation="unit"``). The DTE is compared
    as the gear-referred angular DTE and the force as the net mesh force along the single-point
    LOA, L_sp·F̂_net (docs/formulation.md §4.4).

    Parameters
    ----------
    design : Design
    single : MeanMesh
        Single-point mean mesh (one interface).
    multi : MeanMesh
        Multi-point mean mesh.
    freqs : array_like, shape (n_freq,), Hz
        Mesh frequencies.

    Returns
    -------
    ModelComparison

    Raises
    ------
    SolverInputError
        If ``single`` has more than one interface.
    """
    if single.n_interfaces != 1:
        raise SolverInputError(f"single: must have one interface, has {single.n_interfaces}")
    m_s, m_m = build_model(design, single), build_model(design, multi)
    r_s, r_m = frequency_response(m_s, freqs), frequency_response(m_m, freqs)
    f_single = r_s.net_force @ single.line_of_action[0]
    f_multi = r_m.net_force @ single.line_of_action[0]
    dte, dte_max = _differences(r_m.angular_dte, r_s.angular_dte)
    force, force_max = _differences(f_multi, f_single)
    dk = m_m.K_mesh - m_s.K_mesh
    s = 1.0 / np.sqrt(np.diag(m_s.M))
    scaled = np.outer(s, s)
    return ModelComparison(
        single=r_s,
        multi=r_m,
        angular_dte_difference=dte,
        net_force_difference=force,
        max_angular_dte_difference=dte_max,
        max_net_force_difference=force_max,
        stiffness_difference=dk,
        stiffness_difference_norm=float(np.linalg.norm(dk)),
        stiffness_difference_relative=float(
            np.linalg.norm(dk * scaled, 2) / np.linalg.norm(m_s.K_mesh * scaled, 2)
        ),
    )
