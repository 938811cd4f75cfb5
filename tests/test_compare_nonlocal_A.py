"""The comparison's nonlocal amplitude A: from the calibration's h_stop fit (with its provenance),
a given FemOptions.nonlocal_A, or the documented default when the calibration has no fit."""

import json

import pytest

from coupling_studies.calibration import RECORDED_CALIBRATION, fit_nonlocal_amplitude
from coupling_studies.fem_side import DEFAULT_NONLOCAL_A, FemOptions
from coupling_studies.hopper_comparison import ComparisonOptions, nonlocal_amplitude, rheometer_calibration
from pathlib import Path


def _calibration_file(tmp_path, rows):
    rec = json.loads((Path(__file__).resolve().parents[1] / RECORDED_CALIBRATION).read_text())
    rec["h_stop"] = rows
    rec["nonlocal_A"] = fit_nonlocal_amplitude(rows, rec["mu_s"], rec["mu_s_err"])
    f = tmp_path / "calibration.json"
    f.write_text(json.dumps(rec))
    return f, rec


def test_A_comes_from_the_calibrations_h_stop_fit_with_its_provenance(tmp_path):
    rows = [{"theta_deg": 24.0, "below": 3.0, "above": 5.0, "h_over_d": 4.0}]
    f, rec = _calibration_file(tmp_path, rows)
    options = ComparisonOptions.for_mode(quick=True, calibration_file=str(f), use_cache=False, progress=False)
    calib = rheometer_calibration(options, None, False)
    assert calib.nonlocal_A == pytest.approx(rec["nonlocal_A"]["A"])
    A, source = nonlocal_amplitude(FemOptions(), calib)
    assert A == calib.nonlocal_A
    assert "h_stop" in source and "24°" in source and "pi/2" in source and str(f) in source
    A_given, source_given = nonlocal_amplitude(FemOptions(nonlocal_A=0.8), calib)
    assert A_given == 0.8 and "given" in source_given


def test_without_an_h_stop_fit_the_default_is_used_and_said(tmp_path):
    rows = [{"theta_deg": 24.0, "below": None, "above": 3.0, "h_over_d": None}]  # open: no fit
    f, rec = _calibration_file(tmp_path, rows)
    assert rec["nonlocal_A"]["A"] is None
    options = ComparisonOptions.for_mode(quick=True, calibration_file=str(f), use_cache=False, progress=False)
    calib = rheometer_calibration(options, None, False)
    A, source = nonlocal_amplitude(FemOptions(), calib)
    assert A == DEFAULT_NONLOCAL_A and "not calibrated" in source and "no closed bracket" in source


@pytest.mark.parametrize("bad", [-0.01, 0.1, float("nan"), "0.01", True])
def test_a_bad_nonlocal_kink_width_is_named_with_its_range(bad):
    with pytest.raises(ValueError, match=r"nonlocal_kink_width = .* \[0, 0\.1\)"):
        FemOptions(nonlocal_kink_width=bad)


def test_the_outlet_study_takes_A_from_the_calibration_unless_given_and_passes_the_kink_width():
    """The recorded study config gives no A (each case's FemOptions.nonlocal_A is None, so the
    comparison takes the calibration's fit) and the kink width its cases solve with."""
    import tomllib

    from coupling_studies.studies import study_from_dict

    root = Path(__file__).resolve().parents[1]
    config = tomllib.loads((root / "coupling_studies" / "studies" / "configs" / "outlet_study.toml").read_text())
    study = study_from_dict({"study": config["study"], **config["parameters"]})
    cases = study.cases()
    assert cases and all(c["nonlocal_A"] is None for c in cases)
    assert {c["model"]: c["nonlocal_kink_width"] for c in cases} == {
        "local": 0.01, "dilatant": 0.01, "nonlocal": 0.01, "nonlocal_dilatant": 0.0}
    from coupling_studies.studies.outlet_study import OutletStudy

    given = OutletStudy(wedge_outlets=(0.02,), cone_outlets=(), nonlocal_A=0.7).cases()
    assert all(c["nonlocal_A"] == 0.7 for c in given)
    with pytest.raises(ValueError, match="nonlocal_A = -0.1"):
        OutletStudy(wedge_outlets=(0.02,), nonlocal_A=-0.1)
    with pytest.raises(ValueError, match="nonlocal_kink_width = 0.2"):
        OutletStudy(wedge_outlets=(0.02,), nonlocal_kink_width=0.2)
    with pytest.raises(ValueError, match=r"nonlocal_kink_width = -1 \(nonlocal\)"):
        OutletStudy(wedge_outlets=(0.02,), nonlocal_kink_width={"nonlocal": -1})
    with pytest.raises(ValueError, match="'local'.* are not nonlocal models"):
        OutletStudy(wedge_outlets=(0.02,), nonlocal_kink_width={"local": 0.01})
    one = OutletStudy(wedge_outlets=(0.02,), cone_outlets=(), nonlocal_kink_width=0.02)
    assert {c["model"]: c["nonlocal_kink_width"] for c in one.cases()}["nonlocal_dilatant"] == 0.02
