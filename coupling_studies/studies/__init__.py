"""Sweep studies: flow-pattern map and Beverloo sweeps (steady FEM), DEM Beverloo sweep, the
DEM-vs-continuum outlet-size study.

Each study is a frozen dataclass of its parameters with ``cases()`` (the parameter sets of
:func:`coupling_studies.studies.cases.hopper_flow_case`) and ``analyse(sweep_result, out)``
(figures, JSON, CSV in a report folder).  ``run_study`` runs one end to end.
"""

from coupling_studies.studies.beverloo_sweep import BeverlooStudy
from coupling_studies.studies.dem_beverloo import DemBeverlooStudy
from coupling_studies.studies.flow_pattern_map import FlowPatternMapStudy
from coupling_studies.studies.outlet_study import OutletStudy
from coupling_studies.studies.common import STUDIES, run_study, study_from_dict

__all__ = ["BeverlooStudy", "DemBeverlooStudy", "FlowPatternMapStudy", "OutletStudy", "STUDIES", "run_study",
           "study_from_dict"]
