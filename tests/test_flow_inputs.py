"""Bad inputs of the flow solver raise ValueError naming the problem; a diverging solve raises
SolveDivergedError with its history and last continuation step."""

import numpy as np
import pytest
from skfem import MeshTri

from hopperfem.boundaries import OUTLET, TOP, WALL
from hopperfem.flow import (CoulombFriction, NoSlip, SolveDivergedError, SolverOptions, Surcharge,
                            TractionFree, solve_steady)
from hopperfem.material import GLASS_BEADS_3MM


def box():
    mesh = MeshTri.init_tensor(np.linspace(0.0, 0.05, 4), np.linspace(0, 0.05, 4))
    b = mesh.with_defaults().boundaries
    return mesh.with_boundaries({WALL: np.concatenate([b["left"], b["right"]]), OUTLET: b["bottom"],
                                 TOP: b["top"]})


def test_negative_wall_friction_raises_naming_wall_friction():
    with pytest.raises(ValueError, match="wall_friction"):
        CoulombFriction(-0.1)


def test_unknown_boundary_name_raises():
    bcs = {WALL: NoSlip(), OUTLET: TractionFree(), TOP: TractionFree(), "lid": NoSlip()}
    with pytest.raises(ValueError, match="lid"):
        solve_steady(box(), GLASS_BEADS_3MM, bcs)


def test_mesh_boundary_without_condition_raises():
    with pytest.raises(ValueError, match="top"):
        solve_steady(box(), GLASS_BEADS_3MM, {WALL: NoSlip(), OUTLET: TractionFree()})


def test_axisymmetric_mesh_touching_the_axis_needs_a_symmetry_condition():
    bcs = {WALL: NoSlip(), OUTLET: TractionFree(), TOP: TractionFree()}
    with pytest.raises(ValueError, match="r = 0"):
        solve_steady(box(), GLASS_BEADS_3MM, bcs, SolverOptions(axisymmetric=True))


def test_axisymmetric_mesh_with_negative_radius_raises():
    mesh = box()
    mesh = MeshTri(mesh.p - np.array([[0.02], [0.0]]), mesh.t).with_boundaries(mesh.boundaries)
    bcs = {WALL: NoSlip(), OUTLET: TractionFree(), TOP: TractionFree()}
    with pytest.raises(ValueError, match="r >= 0"):
        solve_steady(mesh, GLASS_BEADS_3MM, bcs, SolverOptions(axisymmetric=True))


@pytest.mark.parametrize("kwargs, name", [
    (dict(epsilon=-1.0), "epsilon"), (dict(epsilon_steps=0), "epsilon_steps"),
    (dict(rtol=2.0), "rtol"), (dict(gravity=float("nan")), "gravity"), (dict(gravity_direction=(1.0, 1.0)), "gravity_direction"),
])
def test_bad_solver_options_raise_naming_the_option(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SolverOptions(**kwargs)


def test_free_fall_through_a_full_width_outlet_raises_with_history():
    # walls without friction and the whole bottom open: no steady state exists
    from hopperfem.flow import FreeSlip
    bcs = {WALL: FreeSlip(), OUTLET: TractionFree(), TOP: Surcharge(0.0)}
    with pytest.raises(SolveDivergedError) as info:
        solve_steady(box(), GLASS_BEADS_3MM, bcs, SolverOptions(max_ptc_iterations=60))
    assert info.value.history and info.value.last_step[0] == 0
    assert isinstance(info.value, RuntimeError)


def test_linear_solvers_agree_and_superlu_marks_a_singular_matrix_with_nan():
    import scipy.sparse as sp

    from hopperfem.linalg import LINEAR_SOLVERS, linear_solver_by_name, superlu_solver

    rng = np.random.default_rng(0)
    a = sp.random(40, 40, density=0.2, random_state=1) + 10.0 * sp.eye(40)
    x = rng.standard_normal(40)
    for name in LINEAR_SOLVERS:
        try:
            solver = linear_solver_by_name(name)
        except ValueError:  # pardiso not installed
            continue
        np.testing.assert_allclose(solver(a, a @ x), x, rtol=1e-8)
    singular = sp.csr_matrix(np.diag([1.0, 0.0, 2.0]))
    assert np.isnan(superlu_solver(singular, np.ones(3))).all()
    with pytest.raises(ValueError, match="linear solver = 'lu'"):
        linear_solver_by_name("lu")
