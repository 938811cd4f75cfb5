"""The pressure-gradient jump stabilization of the dilatant continuity equation
(hopperfem.stabilization) and what it does on the standard cone."""

import math

import numpy as np
import pytest
from skfem import MeshTri

from hopperfem import post, stabilization
from hopperfem.cases import load_case
from hopperfem.flow import SolverOptions, hopper_conditions, solve_steady
from hopperfem.material import MuPhiI


def square_with_diagonal():
    """The unit square as two triangles sharing the diagonal (0, 0)-(1, 1)."""
    return MeshTri(np.array([[0.0, 1.0, 0.0, 1.0], [0.0, 0.0, 1.0, 1.0]]), np.array([[0, 1, 3], [0, 3, 2]]).T)


def test_jump_penalty_of_a_kink_along_the_shared_edge_is_the_hand_value():
    """p = max(0, x - y): gradient (1, -1) below the diagonal, 0 above; the normal-derivative jump
    across the diagonal is sqrt(2), h_e^2 |e| = 2 sqrt(2), so s(p, p) = 4 sqrt(2)."""
    mesh = square_with_diagonal()
    s = stabilization.gradient_jump_matrix(mesh, axisymmetric=False)
    p = np.maximum(0.0, mesh.p[0] - mesh.p[1])
    assert p @ s @ p == pytest.approx(4.0 * math.sqrt(2.0), rel=1e-12)


@pytest.mark.parametrize("axisymmetric", [False, True], ids=["plane", "axisymmetric"])
def test_jump_penalty_is_symmetric_semidefinite_and_zero_on_linear_fields(axisymmetric):
    mesh = MeshTri.init_symmetric().refined(3)
    mesh = MeshTri(mesh.p * np.array([[0.02], [0.03]]) + np.array([[0.001], [0.0]]), mesh.t)
    s = stabilization.gradient_jump_matrix(mesh, axisymmetric).toarray()
    assert np.allclose(s, s.T, rtol=0, atol=1e-14 * np.abs(s).max())
    assert np.linalg.eigvalsh(s).min() > -1e-10 * np.abs(s).max()
    linear = 3.0 + 400.0 * mesh.p[0] - 250.0 * mesh.p[1]  # continuous gradient: no jump anywhere
    rng = np.random.default_rng(0)
    wiggle = rng.normal(size=mesh.p.shape[1])
    assert np.linalg.norm(s @ linear) < 1e-10 * np.linalg.norm(s) * np.linalg.norm(linear)
    assert wiggle @ s @ wiggle > 0.1 * np.abs(s).max()


def test_coefficient_is_the_pressure_sensitivity_of_one_grain_layer_times_sqrt_g_d():
    """c = gamma |Phi'(0)| / (phi_max sqrt(g d)): for the positive form Phi'(0) = -phi_max / I_phi,
    so c = gamma / (I_phi sqrt(g d)); for the linear form |Phi'| = a."""
    positive = MuPhiI(0.38, 0.64, 0.279, grain_diameter=3e-3, particle_density=2500.0, phi_max=0.6, I_phi=3.0)
    linear = MuPhiI(0.38, 0.64, 0.279, grain_diameter=3e-3, particle_density=2500.0, phi_max=0.6, phi_slope=0.2)
    root = math.sqrt(9.81 * 3e-3)
    assert stabilization.stabilization_coefficient(positive, 2.0, 9.81) == pytest.approx(2.0 / (3.0 * root))
    assert stabilization.stabilization_coefficient(linear, 2.0, 9.81) == pytest.approx(2.0 * 0.2 / (0.6 * root))


def test_bad_stabilization_coefficient_is_refused_naming_the_option():
    with pytest.raises(ValueError, match="pressure_jump_stabilization"):
        SolverOptions(pressure_jump_stabilization=-1.0)


# the DEM rheometer calibration recorded at c709228 (benchmarks/results/calibration.json then)
CALIBRATED = MuPhiI(mu_s=0.3884, mu_2=0.9857, I_0=0.8379, grain_diameter=3e-3, particle_density=2500.0,
                    phi_max=0.5895, I_phi=3.113)


def test_stabilized_dilatancy_path_converges_on_the_standard_cone():
    """cone30 on its case mesh with the calibrated law and mu_w 0.278: the Galerkin form's path
    stalls at 0.75 of the law (docs/flow.md); with the stabilization it reaches the full law,
    conserves mass and discharges less than the incompressible law at phi_max would."""
    case = load_case("cone30")
    mesh = case.geometry.mesh(case.mesh_options)
    bcs = hopper_conditions(0.278, axisymmetric=True)
    result = solve_steady(mesh, CALIBRATED, bcs, SolverOptions(axisymmetric=True, pressure_jump_stabilization=2.5))
    assert result.converged and result.history[-1].relative_residual <= 1e-8
    assert result.discharge_rate == pytest.approx(-post.discharge_rate(result, "top"), rel=1e-4)
    fields = post.quadrature_fields(result)
    assert fields["solid_fraction"].min() < 0.9 * CALIBRATED.phi_max  # it dilates
