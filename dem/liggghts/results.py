"""Read an exported LIGGGHTS hopper run back (`dem.liggghts.deck` folder after ``run.sh``).

From ``deck.json`` (what the deck was made with) and ``post/``:

* ``discharge.txt`` -> the discharge record, rows (time [s], cumulative discharged mass [kg],
  count) as ``Simulation.discharge_record()``, and the light series of `dem.hopper`
  (n_particles, n_above_outlet); the rate is `dem.hopper.discharge_rate` over the window (the
  measurement the project's DEM uses, with its batch-means error);
* ``settled.dump`` -> the settled bed: bulk density by `dem.hopper.bulk_density` in the slice
  of the bin `dem.hopper.measure_discharge` uses;
* ``atoms.dump``, ``pairs.dump``, ``walls.dump`` -> `dem.snapshot.Snapshot` list of the averaging
  window with contacts (`dem.averaging.liggghts.read_liggghts`), for `dem.averaging`.

`discharge_run` gives the run as the project's DEM result, a `dem.hopper.DischargeRun` (rate,
rate_se, window, t_open, record, series, snapshots); `dem_side_arrays` flattens it into the
``(arrays, meta)`` pair the hopper comparison's DEM stage caches, so that the comparison can take
a LIGGGHTS run as its DEM side.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from dem.averaging.liggghts import read_liggghts
from dem.hopper import SERIES_COLUMNS, DischargeRun, bulk_density, discharge_rate
from dem.liggghts.deck import (ATOMS_DUMP, DECK_JSON, DISCHARGE_FILE, PAIRS_DUMP, POST, SETTLED_DUMP,
                               WALLS_DUMP)


@dataclass
class LiggghtsRun:
    """A LIGGGHTS hopper run read back (SI units).

    snapshots : list of Snapshot of the averaging window (with pair and wall contacts)
    discharge_record : (k, 3) time [s], cumulative discharged mass [kg], count
    series : dem.hopper's light series ("time", "n_particles", "n_above_outlet", "discharged_mass")
    window : (t_start, t_end) [s] of the snapshots
    dt : time step [s]; t_open : time the outlet opened [s]
    settled : Snapshot of the bed before opening (None if the dump is absent)
    parameters : deck.json
    """

    snapshots: list
    discharge_record: np.ndarray
    series: dict
    window: tuple
    dt: float
    t_open: float
    settled: object = None
    parameters: dict = field(default_factory=dict, repr=False)

    @property
    def diameter(self) -> float:
        return float(self.parameters["options"]["diameter"])

    @property
    def periodic(self) -> tuple:
        return tuple(self.parameters["periodic"])


def read_discharge_table(path) -> np.ndarray:
    """(k, 5) rows of ``discharge.txt``: time [s], cumulative discharged mass [kg], count,
    grains in the box, grains above the outlet plane (comment lines skipped)."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"discharge record {str(path)!r} does not exist (has the deck run?)")
    rows = np.loadtxt(path, comments="#", ndmin=2)
    if rows.size == 0:
        return np.zeros((0, 5))
    if rows.shape[1] != 5:
        raise ValueError(f"{path}: expected 5 columns (time, mass, count, n_particles, n_above_outlet), "
                         f"got {rows.shape[1]}")
    return rows


def read_run(directory, *, contacts: bool = True) -> LiggghtsRun:
    """Read the run in ``directory`` (the deck folder). ``contacts=False`` skips the pair and
    wall dumps (faster; no contact stress)."""
    d = Path(directory)
    meta_path = d / DECK_JSON
    if not meta_path.exists():
        raise ValueError(f"directory {str(d)!r} has no {DECK_JSON}: not a deck written by dem.liggghts.deck")
    params = json.loads(meta_path.read_text())
    dt = float(params["dt"])
    density = float(params["grain_density"])  # [kg/m^3]
    post = d / POST
    table = read_discharge_table(post / DISCHARGE_FILE)
    record = table[:, :3].copy()
    series = {"time": table[:, 0], "n_particles": table[:, 3], "n_above_outlet": table[:, 4],
              "discharged_mass": table[:, 1]}
    settled = None
    t_open = math.nan
    if (post / SETTLED_DUMP).exists():
        settled = read_liggghts(post / SETTLED_DUMP, timestep_size=dt, density=density)[-1]
        t_open = settled.time
    atoms = post / ATOMS_DUMP
    if not atoms.exists():
        raise ValueError(f"{str(atoms)!r} does not exist (has the discharge deck run to the window?)")
    kw = {}
    if contacts:
        kw = dict(pairs=post / PAIRS_DUMP, walls=post / WALLS_DUMP, pair_keywords=params["local_keywords"],
                  wall_keywords=params["local_keywords"])
    snaps = read_liggghts(atoms, timestep_size=dt, density=density, **kw)
    window = (snaps[0].time, snaps[-1].time)
    return LiggghtsRun(snaps, record, series, window, dt, t_open, settled, params)


def discharge_run(run: LiggghtsRun, window=None, n_batches: int = 4) -> DischargeRun:
    """The run as a `dem.hopper.DischargeRun`: the rate by `dem.hopper.discharge_rate` over
    ``window`` (default: the dump window's start to the end of the record) [s]."""
    rec = run.discharge_record
    if window is None:
        window = (run.window[0], float(rec[-1, 0]) if len(rec) else run.window[1])
    window = (float(window[0]), float(window[1]))
    try:
        rate, se = discharge_rate(rec, *window, n_batches=n_batches)
    except ValueError:
        rate, se = math.nan, math.nan
    series = {c: np.asarray(run.series[c], dtype=float) for c in SERIES_COLUMNS}
    return DischargeRun(rate=rate, rate_se=se, window=window, t_open=run.t_open, stopped="time", record=rec,
                        series=series, snapshots=run.snapshots, settled_rms_speed=math.nan)


def settled_bulk_density(snapshot, geometry, diameter: float, periodic=None) -> float:
    """Bulk density [kg/m^3] of a settled bed by `dem.hopper.bulk_density`, in the bin slice
    `dem.hopper.measure_discharge` uses: from 2 d above the transition to 2 d below the bed top
    (95th percentile of the centres), inside the bin less 2 d."""
    r = 0.5 * diameter
    zt, b = geometry.transition_height, 0.5 * geometry.bin_size
    bed_top = float(np.percentile(snapshot.x[:, 2], 95))
    per = snapshot.periodic if periodic is None else periodic
    view = SimpleNamespace(state=snapshot, params=SimpleNamespace(periodic=tuple(bool(p) for p in per),
                                                                  box_lo=tuple(snapshot.box_lo),
                                                                  box_hi=tuple(snapshot.box_hi)))
    return bulk_density(view, zt + 4 * r, max(bed_top - 4 * r, zt + 8 * r), b - 4 * r)


def dem_side_arrays(run: LiggghtsRun) -> tuple[dict, dict]:
    """The run as the ``(arrays, meta)`` of the hopper comparison's DEM stage
    (``coupling_studies.dem_side.run_dem_hopper``): ``arrays["discharge_record"]``, the light
    series table ``arrays["series"]`` (columns `dem.hopper.SERIES_COLUMNS`) and
    ``arrays["s<k>:<field>"]`` (`Snapshot.to_arrays` of every snapshot); ``meta`` with
    n_particles, n_snapshots, window, dt, info."""
    table = np.column_stack([np.asarray(run.series[c], dtype=float) for c in SERIES_COLUMNS])
    arrays = {"discharge_record": np.asarray(run.discharge_record, float), "series": table}
    for k, snap in enumerate(run.snapshots):
        for name, value in snap.to_arrays().items():
            arrays[f"s{k}:{name}"] = value
    p = run.parameters
    meta = {"n_particles": int(run.snapshots[0].n_particles), "n_snapshots": len(run.snapshots),
            "window": [float(run.window[0]), float(run.window[1])], "dt": float(run.dt),
            "info": {"engine": "LIGGGHTS", "t_open": run.t_open, "n_particles": p.get("n_particles"),
                     "outlet_z": p.get("outlet_z"), "series_columns": list(SERIES_COLUMNS), "deck": p}}
    return arrays, meta
