"""Monte Carlo studies over many runs on dask.distributed (``twinslam study``).

:mod:`~twinslam.compare.study.spec` reads a study file into its runs,
:mod:`~twinslam.compare.study.worker` executes one run on a worker,
:mod:`~twinslam.compare.study.engine` spreads the runs over a cluster,
:mod:`~twinslam.compare.study.table` gathers one table and
:mod:`~twinslam.compare.study.report` writes the study report.
"""

from twinslam.compare.study.engine import StudyResult, run_study
from twinslam.compare.study.spec import RunSpec, Study, StudyError, load_study, study_from_mapping

__all__ = [
    "RunSpec",
    "Study",
    "StudyError",
    "StudyResult",
    "load_study",
    "run_study",
    "study_from_mapping",
]
