"""The NLTV contact law (solver.nltv.contact): the compiled scalar function, its numpy twin and
the integration kernel agree bit for bit on every branch, and the law has its defining
properties (shifted backlash, continuity for c = 0, a flank never pulls, gated damping)."""

from __future__ import annotations

import itertools

import numpy as np
import numpy.typing as npt
import pytest
from numba import njit

from solver.nltv import kernel
from solver.nltv.contact import (
    BACK_CONTACT,
    DRIVE_CONTACT,
    NO_CONTACT,
    contact_force,
    contact_force_array,
    contact_state_array,
)

pytestmark = pytest.mark.unit

FloatArray = npt.NDArray[np.float64]

#: Backlash, m: a power of two, so x + B is exact on the grid below (mirror symmetry).
B = 2.0**-13
#: Stiffnesses (N/m, 0 included: the law itself does not skip k = 0) and dampings (N·s/m).
STIFFNESSES = (0.0, 2.0**28, 3.0e8)
DAMPINGS = (0.0, 2.0**11, 1.7e3)


def _x_grid() -> FloatArray:
    """Deflections, m: both kinks exactly and one ulp either side, and drive, gap and back
    values from small to large."""
    u = 2.0**-20 * np.arange(1, 9)  # exact offsets
    edges = [0.0, -B, np.nextafter(0.0, 1.0), np.nextafter(0.0, -1.0), np.nextafter(-B, 0.0),
             np.nextafter(-B, -1.0)]
    return np.unique(np.concatenate([edges, u, -u, -B - u, -B + u, [3e-5, -B - 3e-5, -0.5 * B],
                                     [1e-3, -B - 1e-3]]))


def _xd_grid() -> FloatArray:
    """Deflection rates, m/s: zero, small and large enough to clip the force either way."""
    return np.array([0.0, -0.0, 1e-3, -1e-3, 0.05, -0.05, 2.0, -2.0, 40.0, -40.0])


def _mesh() -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(x, ẋ, k, c) over the whole grid, flattened."""
    grid = itertools.product(_x_grid(), _xd_grid(), STIFFNESSES, DAMPINGS)
    x, xd, k, c = (np.array(v, dtype=np.float64) for v in zip(*grid, strict=True))
    return x, xd, k, c


def _bits(a: FloatArray) -> npt.NDArray[np.int64]:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


@njit
def _compiled_loop(x, xd, k, c, backlash, gate):
    """The law called from nopython code (inlined, as in the kernel)."""
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = contact_force(x[i], xd[i], k[i], c[i], backlash, gate)
    return out


def _through_kernel_rhs(x: FloatArray, xd: FloatArray, k: FloatArray, c: FloatArray,
                        gate: bool) -> FloatArray:
    """The force the kernel's right-hand side computes for one interface with h̃ = e₀, e = 0:
    there x = q₀ and ẋ = q̇₀ exactly."""
    n = kernel.N_DOF
    zeros = np.zeros((n, n))
    h = np.zeros((1, 1, n))
    h[0, 0, 0] = 1.0
    y, dy, force = np.zeros(2 * n), np.zeros(2 * n), np.zeros(1)
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        y[0], y[n] = x[i], xd[i]
        kernel._rhs(y, 0, 1.0, np.ones(n), zeros, zeros, np.zeros(n), np.full((1, 1), k[i]),
                    np.full((1, 1), c[i]), np.zeros((1, 1)), np.zeros((1, 1)), h, B, gate, dy,
                    force)
        out[i] = force[0]
    return out


@pytest.mark.parametrize("gate", [True, False])
def test_compiled_law_and_numpy_twin_agree_bit_for_bit(gate: bool) -> None:
    x, xd, k, c = _mesh()
    twin = contact_force_array(x, xd, k, c, B, gate)
    scalar = np.array([contact_force(*args, B, gate) for args in zip(x, xd, k, c, strict=True)])
    inlined = _compiled_loop(x, xd, k, c, B, gate)
    np.testing.assert_array_equal(_bits(scalar), _bits(twin))
    np.testing.assert_array_equal(_bits(inlined), _bits(twin))
    # the grid covers every branch of the law
    push, pull = k * x + c * xd, k * (x + B) + c * xd
    branches = {
        "drive": (x > 0) & (push > 0), "drive, clipped": (x > 0) & (push < 0),
        "back": (x < -B) & (pull < 0), "back, clipped": (x < -B) & (pull > 0),
        "gap": (x <= 0) & (x >= -B), "gap, damper acting": (x <= 0) & (x >= -B) & (c * xd != 0),
    }
    for name, hit in branches.items():
        assert hit.any(), name


@pytest.mark.parametrize("gate", [True, False])
def test_kernel_rhs_integrates_the_same_law(gate: bool) -> None:
    """The interface force recorded by ``kernel._rhs`` is the law's, bit for bit, wherever the
    interface is inside its contact window (k > 0; the kernel skips k = 0)."""
    x, xd, k, c = _mesh()
    on = k > 0.0
    # the kernel's sums turn a rate of −0.0 into +0.0 (−0.0 + 0.0): compare from +0.0
    x, xd, k, c = x[on], xd[on] + 0.0, k[on], c[on]
    np.testing.assert_array_equal(_bits(_through_kernel_rhs(x, xd, k, c, gate)),
                                  _bits(contact_force_array(x, xd, k, c, B, gate)))


def test_elastic_part_is_the_shifted_backlash_function() -> None:
    """c = 0: F = k f(x), f(x) = x (x > 0), 0 (−B ≤ x ≤ 0), x + B (x < −B)."""
    x = _x_grid()
    for k, gate in itertools.product(STIFFNESSES[1:], (True, False)):
        f = contact_force_array(x, 0.0, k, 0.0, B, gate)
        expected = np.where(x > 0, k * x, np.where(x < -B, k * (x + B), 0.0))
        np.testing.assert_array_equal(f, expected)


def test_continuous_at_both_kinks_without_damping() -> None:
    """c = 0: F is continuous (Lipschitz with constant k) through x = 0 and x = −B, zero at
    both, and non-decreasing in x."""
    k = STIFFNESSES[1]
    x = np.sort(np.concatenate([_x_grid(), np.linspace(-2 * B, B, 2001)]))
    f = contact_force_array(x, 0.0, k, 0.0, B, True)
    assert np.all(np.abs(np.diff(f)) <= k * np.diff(x) * (1.0 + 1e-12))
    assert np.all(np.diff(f) >= 0.0)
    for edge in (0.0, -B):
        assert contact_force(edge, 0.0, k, 0.0, B, True) == 0.0
        for side in (1.0, -1.0):
            near = np.nextafter(edge, edge + side)
            assert abs(contact_force(near, 0.0, k, 0.0, B, True)) <= k * abs(near - edge)


@pytest.mark.parametrize("gate", [True, False])
def test_a_flank_never_pulls(gate: bool) -> None:
    """Drive contact pushes (F ≥ 0), back contact pushes the other way (F ≤ 0), for any ẋ: the
    damper is clipped to zero exactly where k x + c ẋ changes sign."""
    x, xd, k, c = _mesh()
    f = contact_force_array(x, xd, k, c, B, gate)
    drive, back = x > 0.0, x < -B
    assert np.all(f[drive] >= 0.0) and np.all(f[back] <= 0.0)
    push, pull = k * x + c * xd, k * (x + B) + c * xd
    np.testing.assert_array_equal(f[drive], np.maximum(push[drive], 0.0))
    np.testing.assert_array_equal(f[back], np.minimum(pull[back], 0.0))
    assert np.all(f[drive & (push < 0.0)] == 0.0) and np.all(f[back & (pull > 0.0)] == 0.0)


def test_damping_in_the_gap_is_gated() -> None:
    """−B ≤ x ≤ 0: no force with gating; c ẋ (either sign) without."""
    x, xd, k, c = _mesh()
    gap = (x <= 0.0) & (x >= -B)
    gated = contact_force_array(x, xd, k, c, B, True)
    ungated = contact_force_array(x, xd, k, c, B, False)
    assert np.all(gated[gap] == 0.0)
    np.testing.assert_array_equal(ungated[gap], (c * xd)[gap])
    assert np.any(ungated[gap] > 0.0) and np.any(ungated[gap] < 0.0)
    # in contact the gate changes nothing
    np.testing.assert_array_equal(gated[~gap], ungated[~gap])


def test_back_contact_mirrors_drive_contact() -> None:
    """The coast side reuses the drive-side parameters: F(−B − u, −ẋ) = −F(u, ẋ) for u > 0
    (exact here: B and the offsets are powers of two)."""
    u = 2.0**-20 * np.arange(1, 9)[:, None]
    xd = _xd_grid()[None, :]
    for k, c in itertools.product(STIFFNESSES, DAMPINGS):
        drive = contact_force_array(u, xd, k, c, B, True)
        back = contact_force_array(-B - u, -xd, k, c, B, True)
        np.testing.assert_array_equal(back, -drive)


def test_contact_states_use_the_law_thresholds() -> None:
    """Drive ⇔ x > 0, back ⇔ x < −B, the gap (edges included, and NaN) is no contact; gated
    and undamped, the force is non-zero exactly in contact."""
    x = np.concatenate([_x_grid(), [np.nan]])
    state = contact_state_array(x, B)
    assert state.dtype == np.int8 and state.shape == x.shape
    np.testing.assert_array_equal(state == DRIVE_CONTACT, x > 0.0)
    np.testing.assert_array_equal(state == BACK_CONTACT, x < -B)
    assert state[x == 0.0] == NO_CONTACT and state[x == -B] == NO_CONTACT
    assert state[-1] == NO_CONTACT
    f = contact_force_array(x[:-1], 0.0, STIFFNESSES[1], 0.0, B, True)
    np.testing.assert_array_equal(f != 0.0, state[:-1] != NO_CONTACT)
    np.testing.assert_array_equal(contact_state_array(x.reshape(1, -1), B), state[None, :])


def test_numpy_twin_broadcasts() -> None:
    x = np.array([[-2 * B], [-0.5 * B], [1e-5]])
    f = contact_force_array(x, np.array([0.0, 1.0]), 1e8, 1e3, B, False)
    assert f.shape == (3, 2) and f.dtype == np.float64
    assert contact_force_array(1e-5, 0.0, 1e8, 0.0, B, True).shape == ()


@pytest.mark.parametrize("gate", [True, False])
def test_non_finite_inputs_agree(gate: bool) -> None:
    """NaN and ±inf go through both implementations alike (a NaN deflection is in the gap)."""
    special = (np.nan, np.inf, -np.inf, 1e-5, -0.5 * B, -B - 1e-5)
    grid = itertools.product(special, (np.nan, np.inf, -np.inf, 1.0, -1.0), (0.0, 1e8),
                             (0.0, 1e3))
    x, xd, k, c = (np.array(v, dtype=np.float64) for v in zip(*grid, strict=True))
    with np.errstate(invalid="ignore"):
        twin = contact_force_array(x, xd, k, c, B, gate)
        scalar = np.array([contact_force(*a, B, gate) for a in zip(x, xd, k, c, strict=True)])
    np.testing.assert_array_equal(scalar, twin)  # NaN where NaN, equal elsewhere
    assert np.all(twin[np.isnan(x) & np.isfinite(xd) & (c == 0.0)] == 0.0)
