"""Filled 30 degree hoppers: wall normal stress against the differential slice (Walker/Motzkus)
method with the stress ratios from theory, and the ``hopperfem fill`` command end to end."""

import functools
import json
import math

import numpy as np
import pytest

from hopperfem.cases import load_case
from hopperfem.conditions import WallContact
from hopperfem.elastoplastic import ElastoPlasticMaterial
from hopperfem.static import FillOptions, solve_static
from hopperfem.validate import SLICE_MATERIAL, hopper_fill_against_slice

RHO, G = SLICE_MATERIAL["bulk_density"], SLICE_MATERIAL["g"]
PHI_W, PHI = SLICE_MATERIAL["wall_friction_angle_deg"], SLICE_MATERIAL["friction_angle_deg"]


@functools.cache
def filled(name, n_layers=0, cohesion=0.0):
    """`hopper_fill_against_slice`, each fill solved once per test process (the slice test and the
    force balance test read the same gravity-loaded fill; nothing mutates it)."""
    return hopper_fill_against_slice(name, n_layers=n_layers, cohesion=cohesion)


def slice_differences(name, n_layers=0, cohesion=0.0):
    """The filled hopper (`filled`) against the slice method over 0.1-0.8 z_t: the relative
    difference of the wall normal stress at the 15 heights ("relative", at "z_over_zt"), its rms
    and mean; the largest |tau_w / (mu_w sigma_n) - 1| ("slip"); the largest relative difference of
    the contact wall pressure from the projected bulk stress n.sigma.n below 0.6 z_t ("bulk"); the
    largest yield function over the largest stress ("yield"); the number of elements and the
    largest FE wall normal stress over 0.1-0.8 z_t [Pa]."""
    h = filled(name, n_layers, cohesion)
    result, material, z, normal = h["result"], h["material"], h["z"], h["normal"]
    zt = h["geometry"].transition_height
    right = result.wall.x > 0
    rel = (normal - h["predicted"]) / h["predicted"]
    bulk = result.bulk_wall_stress()
    smooth = z < 0.6 * zt  # away from the kink at the transition, where the contact tractions oscillate
    bulk_normal = np.interp(z[smooth], bulk.z[right], bulk.normal_stress[right])
    from hopperfem.elastoplastic import yield_function

    return {"relative": rel.tolist(), "z_over_zt": (z / zt).tolist(), "rms": float(np.sqrt(np.mean(rel**2))),
            "mean": float(np.mean(rel)),
            "slip": float(np.max(np.abs(h["shear"] / (math.tan(math.radians(PHI_W)) * normal) - 1))),
            "bulk": float(np.max(np.abs(normal[smooth] / bulk_normal - 1))),
            "yield": float(yield_function(result.stress, material).max() / np.abs(result.stress).max()),
            "converged": bool(result.history[-1].converged), "elements": int(result.mesh.t.shape[1]),
            "max_normal": float(normal.max())}


SLICE_CASES = [("wedge30", 0, 0.0, 0.09), ("cone30", 0, 0.0, 0.09), ("wedge30", 5, 0.0, 0.05),
               ("cone30", 6, 0.0, 0.05), ("cone30", 6, 16.0, 0.06)]
"""(case, n_layers, cohesion [Pa], rms tolerance) of `test_hopper_wall_stress_follows_the_slice_method`."""


@pytest.mark.parametrize("name, n_layers, cohesion, rms_tolerance", SLICE_CASES)
def test_hopper_wall_stress_follows_the_slice_method(name, n_layers, cohesion, rms_tolerance):
    """Cohesionless sand under gravity load steps or filled layer by layer (with the default
    filling cohesion, removed at the end), and a slightly cohesive sand filled in layers. The
    measured differences are recorded in benchmarks/results/verification_static.json
    (docs/static.md)."""
    d = slice_differences(name, n_layers, cohesion)
    print(f"{name} layers={n_layers}: rms relative difference FE vs slice = {d['rms']:.3f}, "
          f"mean {d['mean']:+.3f}")
    assert d["rms"] < rms_tolerance
    assert abs(d["mean"]) < 0.03  # no overall bias; the shape differs (docs/static.md)
    assert d["slip"] < 0.02  # the wall slips: tau_w = mu_w sigma_n in the hopper section
    # the wall tractions of the penalty contact equal the projected bulk stress n.sigma.n
    assert d["bulk"] < 0.02
    assert d["converged"]
    # the final state belongs to the true (cohesionless) material: admissible everywhere
    assert d["yield"] <= 1e-8


def test_slice_reference_fails_on_a_wrong_wall_friction():
    """The check can fail: an FE fill with a wall friction angle of 30 deg differs from the
    slice prediction for 20 deg by more than the tolerance."""
    h = hopper_fill_against_slice("cone30", wall_friction_angle_deg=30.0)
    rel = h["normal"] / h["predicted"] - 1
    assert np.sqrt(np.mean(rel**2)) > 0.09


def test_fill_command_writes_fields_summary_and_figures(tmp_path):
    from hopperfem.cli import main

    case = tmp_path / "small.toml"
    case.write_text(
        '[geometry]\nkind = "conical"\nhalf_angle_deg = 30.0\noutlet_diameter = 0.02\n'
        "bin_diameter = 0.05\nbin_height = 0.02\n\n[mesh]\nelement_size = 0.006\n\n"
        "[elastoplastic]\nyoungs_modulus = 4e6\npoisson_ratio = 0.25\nfriction_angle_deg = 32.0\n"
        "dilatancy_angle_deg = 4.0\ncohesion = 20.0\n\n[fill]\nwall_friction = 0.3\nn_layers = 3\n"
    )
    out = tmp_path / "out"
    assert main(["fill", str(case), "--out", str(out), "--quiet"]) == 0
    for name in ("fields.vtu", "fields.xdmf", "state.npz", "summary.json", "wall_stress.png",
                 "axis_stress.png", "plastic_zone.png"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["material"]["youngs_modulus"] == 4e6
    assert summary["fill"]["wall_friction"] == pytest.approx(0.3)
    assert summary["fill"]["n_layers"] == 3 and summary["axisymmetric"]
    assert {h["stage"] for h in summary["history"]} == {1, 2, 3}
    assert max(summary["wall"]["normal_stress"]) > 0


@pytest.mark.parametrize(
    "section, text, field",
    [
        ("elastoplastic", "poisson_ratio = 0.5", "poisson_ratio"),
        ("elastoplastic", "youngs_modulus = -1.0", "youngs_modulus"),
        ("elastoplastic", "dilatancy_angle_deg = 40.0", "dilatancy_angle_deg"),
        ("fill", "wall_friction_angle_deg = 95.0", "wall_friction_angle_deg"),
        ("fill", "bogus = 1", "bogus"),
    ],
)
def test_fill_command_rejects_bad_input_by_name(tmp_path, capsys, section, text, field):
    from hopperfem.cli import main

    case = tmp_path / "bad.toml"
    case.write_text(
        '[geometry]\nkind = "conical"\nhalf_angle_deg = 30.0\noutlet_diameter = 0.02\n'
        f"bin_diameter = 0.05\nbin_height = 0.02\n\n[mesh]\nelement_size = 0.006\n\n[{section}]\n{text}\n"
    )
    assert main(["fill", str(case), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert field in capsys.readouterr().err


def test_case_sections_give_material_and_options_and_keywords_override_them(tmp_path):
    from hopperfem.cases.fill import DEFAULT_MATERIAL, static_inputs_from_case

    geometry = ('[geometry]\nkind = "conical"\nhalf_angle_deg = 30.0\noutlet_diameter = 0.02\n'
                "bin_diameter = 0.05\nbin_height = 0.02\n\n[mesh]\nelement_size = 0.006\n\n")
    path = tmp_path / "case.toml"
    path.write_text(geometry + "[elastoplastic]\ncohesion = 50.0\n\n"
                    "[fill]\nwall_friction = 0.5\nn_layers = 3\n")
    case = load_case(str(path))
    material, wall, options = static_inputs_from_case(case)
    assert material.cohesion == 50.0
    assert material.youngs_modulus == DEFAULT_MATERIAL["youngs_modulus"]  # unset keys: defaults
    assert wall.wall_friction == 0.5 and not wall.unilateral_contact
    assert (options.n_layers, options.n_load_steps) == (3, FillOptions().n_load_steps)
    assert options.axisymmetric  # from the conical geometry
    material, wall, options = static_inputs_from_case(case, cohesion=10.0, n_layers=0,
                                                      n_load_steps=5, element_order=1,
                                                      wall_friction_angle_deg=25.0)
    assert material.cohesion == 10.0
    assert (options.n_layers, options.n_load_steps, options.element_order) == (0, 5, 1)
    assert wall.wall_friction == pytest.approx(math.tan(math.radians(25.0)), rel=1e-15)
    path.write_text(geometry + "[fill]\nwall_friction = 0.5\nwall_friction_angle_deg = 20.0\n")
    with pytest.raises(ValueError, match="not both"):
        static_inputs_from_case(load_case(str(path)))


def wall_pressure_change_on_halving(name, coarse=None):
    """Max relative change of the hopper wall pressure over 0.1-0.6 z_t when the mesh size of
    the case (or ``coarse`` [m]) is halved, outlet refinement scaled alike."""
    material = ElastoPlasticMaterial(5e6, 0.3, PHI, bulk_density=RHO)
    base = load_case(name).mesh_options
    coarse = base.element_size if coarse is None else coarse
    profiles = []
    for size in (coarse, coarse / 2):
        case = load_case(name).with_mesh_options(
            element_size=size, outlet_element_size=base.outlet_element_size / base.element_size * size)
        result = solve_static(case.mesh(), material, WallContact.from_angle(PHI_W),
                              FillOptions(axisymmetric=case.geometry.axisymmetric))
        zt = case.geometry.transition_height
        z = np.linspace(0.1 * zt, 0.6 * zt, 11)
        right = result.wall.x > 0
        profiles.append(np.interp(z, result.wall.z[right], result.wall.normal_stress[right]))
    return float(np.max(np.abs(profiles[0] / profiles[1] - 1)))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["wedge30", "cone30"])
def test_hopper_wall_stress_is_mesh_converged(name):
    """Halving the case's mesh size changes the hopper wall pressure (0.1-0.6 z_t) by < 3 %
    (measured: benchmarks/results/verification_static.json)."""
    assert wall_pressure_change_on_halving(name) < 0.03


def test_hopper_wall_stress_is_mesh_converged_reduced():
    """Reduced twin of the slow mesh-convergence test: cone30 at 6 mm and 3 mm changes by < 4 %
    (measured: benchmarks/results/verification_static.json)."""
    assert wall_pressure_change_on_halving("cone30", coarse=0.006) < 0.04


def test_hopper_wall_stress_is_mesh_converged_reduced_wedge30():
    """Reduced twin of the slow mesh-convergence test for wedge30: 8 mm and 4 mm (outlet 2 / 1 mm)
    change the hopper wall pressure (0.1-0.6 z_t) by < 4.5 % (measured: verification_static.json)."""
    assert wall_pressure_change_on_halving("wedge30", coarse=0.008) < 0.045


def wall_and_plug_support(name):
    """Vertical force balance of the filled hopper (`filled`, gravity loaded) from the reported
    wall stresses and the stress on the plug: ``(wall support, plug force)`` as fractions of the
    weight."""
    h = filled(name, 0, 0.0)  # the slice test's key: one solve per process for both tests
    result, geometry = h["result"], h["geometry"]
    assert result.material == ElastoPlasticMaterial(5e6, 0.3, 30.0, bulk_density=RHO)
    axi = geometry.axisymmetric
    wall = result.wall
    right = wall.x > 0
    s = geometry.wall_coordinate(np.column_stack([wall.x, wall.z]))[right]
    profile = result.wall_profile()  # the same right-hand wall points, ordered by arc length
    np.testing.assert_allclose(profile.s, np.sort(s))
    np.testing.assert_array_equal(profile.in_hopper, profile.s < geometry.hopper_wall_length)
    order = np.argsort(s)
    # vertical force of the wall on the material per unit wall area
    lift = (-wall.normal_stress * wall.normal[1] + wall.shear_stress * wall.tangent[1])[right]
    perimeter = 2 * np.pi * wall.x[right] if axi else 2.0 * np.ones(right.sum())  # both walls
    wall_support = np.trapezoid((lift * perimeter)[order], s[order])
    a = geometry.outlet_size / 2
    x = np.linspace(0.0 if axi else -a, a, 201)
    x_in = np.clip(x, -a * 0.999, a * 0.999)
    if axi:
        x_in = np.maximum(x_in, 1e-6 * a)
    s_zz = result.sample(result.nodal_stress()[1], x_in, np.full_like(x, 1e-7))
    plug = np.trapezoid(-s_zz * (2 * np.pi * x if axi else 1.0), x)
    weight = RHO * G * (geometry.volume if axi else geometry.area)  # plane: per unit depth
    return float(wall_support / weight), float(plug / weight)


@pytest.mark.parametrize("name", ["wedge30", "cone30"])
def test_walls_and_plug_carry_the_weight(name):
    """Vertical force balance of the filled hopper from the reported wall stresses and the
    stress on the plug: wall support + plug force = weight, to 2 %. The fill is the slice test's
    gravity-loaded one (SLICE_MATERIAL: E 5 MPa, nu 0.3, phi 30 deg, phi_w 20 deg, the case's mesh)."""
    wall, plug = wall_and_plug_support(name)
    print(f"{name}: wall {wall:.3f} + plug {plug:.3f} of the weight")
    assert wall + plug == pytest.approx(1.0, rel=0.02)
    assert 0.05 < plug < 0.5
