"""Robustness studies (docs/robustness/README.md): many runs of one scenario, each with the plant
drawn from the scenario's ``uncertainty:``, under every controller, on Dask distributed.

* :mod:`.spec`: the study file (base scenario, overrides, controllers, samples, seed);
* :mod:`.sampling`: sample k, drawn once from (seed, k), run under every controller;
* :mod:`.execution`: one Dask task per run (LocalCluster by default);
* :mod:`.store`: one Parquet row per run, written as results arrive, resumable;
* :mod:`.report`: distributions, the paired verdict, sensitivity, worst samples;
* :mod:`.calibration`, :mod:`.calibration_report`: each sample before and after a kinematic
  calibration in the twin, and their comparison (docs/calibration.md).

``run_study(path_or_study, out_dir)`` is the entry point; ``stewart-drake study`` its CLI.
"""

from stewart_drake.studies.run import StudyResult, run_study
from stewart_drake.studies.sampling import draw_sample, draw_samples
from stewart_drake.studies.spec import Study, StudyConfig, load_study
from stewart_drake.studies.store import ResultStore

__all__ = [
    "ResultStore",
    "Study",
    "StudyConfig",
    "StudyResult",
    "draw_sample",
    "draw_samples",
    "load_study",
    "run_study",
]
