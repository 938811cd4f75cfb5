"""Jenike's conical mass-flow limit: closed form against the radial stress field it summarises.

(Published chart readings: tests/test_jenike_published.py, two complete conical readings from
Rhodes' exercises and worked example, δ = 30° and 40°.  The theory check below covers the
rest of the chart, δ = 30…70°, where no published reading is on record.)

Reference points: Jenike's design charts (Jenike 1964, Utah Engineering Experiment Station
Bulletin 123) plot the wall half-angle at which his radial stress field for a converging
cone ceases to exist.  No digitised copy of those charts was available to this project, so
the chart curves are recomputed here from the same theory (``conical_radial_field_limit``:
Mohr–Coulomb at yield, hoop stress = major principal stress, stresses ∝ distance from the
apex, integrated from the axis).  That solver shares no code or formula with the closed form;
the test checks that the closed form reproduces the chart points of docs/sweeps.md's table within
1° over δ = 40…70°, φ_w = 0…30°, and that the table is these values.  (At δ = 30° the closed form is 1.1° low - documented in
docs/sweeps.md - and is checked to 1.5° only.)
"""

from __future__ import annotations

import pytest

from coupling_studies.jenike import (
    conical_mass_flow_limit,
    conical_radial_field_limit,
    wall_stress_angle_deg,
    wedge_mass_flow_limit,
)

def _doc_table():
    """docs/sweeps.md's table of the closed form against the radial field: {(δ, φ_w): (closed, field)}."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "sweeps.md").read_text()
    lines = text[text.index("| δ [°] | φ_w [°] | closed form [°] | radial field [°] |"):].splitlines()[2:]
    rows = {}
    for line in lines:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 4:
            break
        rows[float(cells[0]), float(cells[1])] = (cells[2], cells[3])
    return rows


DOC_TABLE = _doc_table()
CHART_POINTS = [k for k in DOC_TABLE if k[0] >= 40.0]


@pytest.mark.parametrize("delta,phi_w", CHART_POINTS)
def test_conical_closed_form_matches_radial_stress_field_within_1_degree(delta, phi_w):
    """Within 1° (docs/sweeps.md: within 0.25° over its table's δ = 40…70° rows); the table's
    values are these at the digits shown."""
    closed, chart = conical_mass_flow_limit(delta, phi_w), conical_radial_field_limit(delta, phi_w, n_scan=24)
    assert abs(closed - chart) < 1.0
    assert abs(closed - chart) <= 0.255
    assert DOC_TABLE[delta, phi_w] == (f"{closed:.2f}", f"{chart:.2f}")


def test_conical_closed_form_at_low_effective_friction_within_1p5_degrees():
    """Within 1.5° (docs/sweeps.md: 1.1° at δ = 30°, its table's first row)."""
    closed, chart = conical_mass_flow_limit(30.0, 10.0), conical_radial_field_limit(30.0, 10.0, n_scan=24)
    assert abs(closed - chart) < 1.5
    assert round(abs(closed - chart), 1) == 1.1
    assert DOC_TABLE[30.0, 10.0] == (f"{closed:.2f}", f"{chart:.2f}")


def test_wall_stress_angle_satisfies_mohr_circle_at_wall():
    """tan φ_w = sin δ sin 2β / (1 + sin δ cos 2β): the wall yield locus touches the circle."""
    import math

    for delta, phi_w in [(40.0, 12.0), (55.0, 25.0), (65.0, 5.0)]:
        b = math.radians(wall_stress_angle_deg(delta, phi_w))
        s = math.sin(math.radians(delta))
        ratio = s * math.sin(2 * b) / (1 + s * math.cos(2 * b))
        assert ratio == pytest.approx(math.tan(math.radians(phi_w)), rel=1e-12)


def test_limit_falls_with_wall_friction_and_wedge_is_flatter():
    limits = [conical_mass_flow_limit(50.0, w) for w in (0, 10, 20, 30, 40)]
    assert all(a > b for a, b in zip(limits, limits[1:]))
    est, lo, hi = wedge_mass_flow_limit(50.0, 20.0)
    assert lo < est < hi and est > conical_mass_flow_limit(50.0, 20.0)


def test_wall_rougher_than_material_is_rejected():
    with pytest.raises(ValueError, match="wall_friction_deg"):
        conical_mass_flow_limit(30.0, 35.0)
    with pytest.raises(ValueError, match="effective_friction_deg"):
        conical_mass_flow_limit(95.0, 10.0)
