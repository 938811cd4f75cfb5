"""The steady driver's reduced Jacobian (element blocks scattered straight into the fixed
pattern of ``T^T J T``, hopperfem.nonlinear.ContinuationDriver) equals the product of the full
sparse Jacobian with the constraint map, on a hopper whose inclined Coulomb walls rotate the
wall unknowns; the compiled scatter equals ``np.bincount``."""

import numpy as np
import pytest

from hopperfem import element_kernels
from hopperfem.cases import load_case
from hopperfem.conditions import hopper_conditions
from hopperfem.flow import FlowProblem, SolverOptions
from hopperfem.geometry import MeshOptions
from hopperfem.material import GLASS_BEADS_3MM
from hopperfem.nonlinear import ContinuationDriver, regularization_of


def test_scatter_add_equals_weighted_bincount():
    rng = np.random.default_rng(3)
    position = rng.integers(0, 50, size=2000)
    weight, values = rng.normal(size=2000), rng.normal(size=2000)
    out = np.full(50, 2.0)
    element_kernels.scatter_add(position, weight, values, out)
    expected = 2.0 + np.bincount(position, weights=weight * values, minlength=50)
    assert np.allclose(out, expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("newton", [True, False], ids=["newton", "picard"])
def test_reduced_jacobian_equals_constraint_product_of_full_jacobian(newton):
    geometry = load_case("wedge30").geometry
    mesh = geometry.mesh(MeshOptions(element_size=0.016, outlet_element_size=0.004))
    options = SolverOptions()
    problem = FlowProblem(mesh, GLASS_BEADS_3MM, hopper_conditions(wall_friction=0.3), options)
    driver = ContinuationDriver(problem, None, options)
    assert np.unique(np.round(np.abs(driver._weight), 6)).size > 2  # rotated wall unknowns
    reg = regularization_of(GLASS_BEADS_3MM, options)
    rng = np.random.default_rng(5)
    y = np.concatenate([rng.normal(scale=0.02, size=driver.T.shape[1])])
    r, j, _ = driver._linearize(y, reg, 1.0, newton=newton)
    r_full, j_full = problem.linearize(driver.full(y), reg, 1.0, newton)
    expected = (driver.TT @ j_full @ driver.T).toarray()
    assert np.abs(j.toarray() - expected).max() <= 1e-10 * np.abs(expected).max()
    assert np.allclose(r, driver.TT @ r_full, rtol=0, atol=1e-12 * np.abs(r).max())
