"""Studies: grids of trainings (team size × W_f × any config key, R seeds per cell), each cell
trained and evaluated into its own run directory, and the report drawn from them (SPEC §4–5)."""

from sosrl.studies.cluster import DaskBackend, connect
from sosrl.studies.config import Cell, StudyConfig, load_study, plan
from sosrl.studies.report import make_report
from sosrl.studies.runner import Backend, LocalBackend, StudyFailed, run_study
from sosrl.studies.task import UnitTask, run_unit

__all__ = [
    "Backend",
    "Cell",
    "DaskBackend",
    "LocalBackend",
    "StudyConfig",
    "StudyFailed",
    "UnitTask",
    "connect",
    "load_study",
    "make_report",
    "plan",
    "run_study",
    "run_unit",
]
