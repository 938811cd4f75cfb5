"""The held recycling's drop speed-up (`dem.simulation._HOLD_SPEEDUP`) is the smallest measured one
that holds every hopper of the outlet study (docs/dem.md): on the study's fastest bed top, the
30° wedge at D/d 30, the code's speed-up holds the bed at the fill height and 2× lets it sink.
Slow (two DEM hoppers of ~20,000 grains, about 7 minutes on one core): `pytest -m slow`."""

import pytest

FILL_TOLERANCE_D = 2.0  # |bed surface - fill| within two diameters: held (the study's beds: +0.1...+0.9 d)
SUNK_D = 4.0  # more than four diameters below the fill: not held (measured at 2x: -6.0 d)


def _bed_offset_over_d():
    from coupling_studies.dem_side import free_surface_height, run_dem_hopper, snapshots_from_arrays
    from coupling_studies.hopper_comparison import ComparisonOptions
    from coupling_studies.studies.outlet_cases import study_geometry

    opts = ComparisonOptions.for_mode(quick=False, calibration="rheometer", seed=1, progress=False)
    d = opts.dem.diameter
    geometry = study_geometry("wedge", 0.09, 2.5, 30.0, 0.4, d)  # the study's wedge at D/d 30
    arrays, meta = run_dem_hopper(geometry, opts.dem)
    surface = free_surface_height(snapshots_from_arrays(arrays), geometry, d)
    return (surface - geometry.top_height) / d, meta["info"]["waiting_window"]


@pytest.mark.slow
def test_the_code_speedup_holds_the_fastest_study_bed_and_two_does_not(monkeypatch):
    import dem.simulation as simulation

    assert simulation._HOLD_SPEEDUP > 2.0
    offset, waiting = _bed_offset_over_d()
    assert abs(offset) <= FILL_TOLERANCE_D, (offset, waiting)
    monkeypatch.setattr(simulation, "_HOLD_SPEEDUP", 2.0)
    offset2, waiting2 = _bed_offset_over_d()
    assert offset2 < -SUNK_D and waiting2["min"] > 0, (offset2, waiting2)
