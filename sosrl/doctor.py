"""``sosrl doctor``: every artefact of a run, pack or study directory checked, and the repair.

Each file is read by the loader that sosrl itself reads it with (:mod:`sosrl.rundir.read`,
:func:`~sosrl.trainers.checkpoint.check_belongs`, :func:`~sosrl.trainers.episodes.load_episodes`,
:func:`~sosrl.config.load_yaml`), so what the doctor passes, sosrl reads; what it does not is
reported as ``missing``, ``broken`` or ``leftover`` (the temporary file of a write cut short),
with the message the loader gave. Then the commands that repair the directory, in order: a
training that stopped is completed by ``sosrl train --resume`` (it makes whatever output is
missing, from the checkpoint), a study by running it again. Nothing is written.
"""

from __future__ import annotations

import shlex
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sosrl.config import ConfigError, from_dict, load_yaml
from sosrl.errors import CheckpointConfigError, CheckpointVersionError, InputError
from sosrl.experiment import ExperimentConfig, preset_dir
from sosrl.files import stale_temporaries
from sosrl.rundir.layout import (
    CHECKPOINT,
    CONFIG,
    EPISODES,
    EVAL,
    EVAL_TABLE,
    FINAL_OUTPUTS,
    NETWORKS,
    PACK_RECORD,
    SUMMARY,
    TRAJECTORY,
    read_pack_record,
    training_lock,
)
from sosrl.rundir.read import read_eval_table, read_networks, read_run_config, read_summary
from sosrl.studies.config import StudyConfig
from sosrl.studies.layout import CELL_VALUES, STUDY_RECORD, cell_dirs, cell_state, pack_dirs
from sosrl.trainers.checkpoint import check_belongs
from sosrl.trainers.episodes import load_episodes

PNG = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class Finding:
    """One artefact's state: ``ok``, ``missing``, ``broken``, ``leftover`` (the temporary
    file of a write cut short), ``busy`` (a training holds the directory now) or, for a
    study's cell, ``unfinished``."""

    path: Path
    state: str
    detail: str = ""
    error: InputError | OSError | None = field(default=None, compare=False, repr=False)
    """What the loader raised for a ``broken`` file: the repair depends on its type."""


@dataclass
class Report:
    """What :func:`examine` found in a directory, and the commands that repair it."""

    kind: str
    """``run``, ``pack`` or ``study``."""
    folder: Path
    findings: list[Finding] = field(default_factory=list)
    repairs: list[str] = field(default_factory=list)

    @property
    def healthy(self) -> bool:
        return all(f.state == "ok" for f in self.findings)

    def add(self, path: Path, check: Callable[[], Any], optional: bool = False) -> Any:
        """Run ``check`` (a loader) on ``path``: its result, or None when the file is missing
        or broken (recorded either way; a missing ``optional`` file is not a problem)."""
        if not path.exists():
            if not optional:
                self.findings.append(Finding(path, "missing"))
            return None
        try:
            value = check()
        except (InputError, OSError) as err:
            detail = _without_path(" ".join(str(err).split()), path)
            self.findings.append(Finding(path, "broken", detail, err))
            return None
        self.findings.append(Finding(path, "ok"))
        return value if value is not None else True

    def state_of(self, path: Path) -> str | None:
        """The state recorded for ``path`` (None: not checked)."""
        return next((f.state for f in reversed(self.findings) if f.path == path), None)

    def error_of(self, path: Path) -> InputError | OSError | None:
        """What the loader of ``path`` raised (None: it passed, or was not checked)."""
        return next((f.error for f in reversed(self.findings) if f.path == path), None)

    def drop(self, path: Path) -> None:
        self.findings = [f for f in self.findings if f.path != path]


def examine(folder: Path) -> Report:
    """Check the run, pack or study directory ``folder`` (see the module docstring)."""
    if (folder / STUDY_RECORD).is_file():
        return _study(folder)
    if (folder / PACK_RECORD).is_file():
        return _training(Report("pack", folder), folder)
    if (folder / CONFIG).is_file():
        return _training(Report("run", folder), folder)
    raise ConfigError("DIR", str(folder), "not a run, pack or study directory")


def _training(report: Report, folder: Path) -> Report:
    """A run directory, or a pack directory of runs trained as one, and their repair."""
    if _busy(folder):
        report.findings.append(
            Finding(folder, "busy", "a training holds it now; check again later")
        )
        return report
    if report.kind == "pack":
        run_dirs = report.add(folder / PACK_RECORD, lambda: read_pack_record(folder))
        if run_dirs is None:
            report.repairs.append(f"restore {folder / PACK_RECORD}")
            return report
    else:
        run_dirs = [folder]
    configs = [report.add(d / CONFIG, lambda d=d: read_run_config(d / CONFIG)) for d in run_dirs]
    if not all(configs):
        report.repairs.append("restore each config.yaml listed above")
        return report
    for run_dir, cfg in zip(run_dirs, configs, strict=True):
        _outputs(report, run_dir, cfg)
        _leftovers(report, run_dir)
    if folder not in run_dirs:
        _leftovers(report, folder)
    outputs = [d / name for d in run_dirs for name in FINAL_OUTPUTS]
    finished = all(report.state_of(p) == "ok" for p in outputs)
    checkpoint = folder / CHECKPOINT
    report.add(checkpoint, lambda: check_belongs(checkpoint, configs))
    state = report.state_of(checkpoint)
    problem = report.error_of(checkpoint)
    if finished and (state == "missing" or isinstance(problem, CheckpointVersionError)):
        report.drop(checkpoint)  # only a resume needs it
        report.findings.append(Finding(checkpoint, "ok"))
        state = "ok"
    report.repairs += _repairs(report, folder, outputs, state, problem)
    return report


def _repairs(
    report: Report,
    folder: Path,
    outputs: list[Path],
    state: str,
    problem: InputError | OSError | None,
) -> list[str]:
    """The commands that complete or restore a run or pack directory: a resume makes every
    output that is missing from the final checkpoint (or trains again from the beginning when
    none was ever written), so what is broken is removed first. A checkpoint that is whole
    but cannot resume here (``problem``, what its check raised) is kept: one trained under
    another config waits for its config.yaml, one of another version for that version."""
    if isinstance(problem, CheckpointConfigError):
        return [f"restore the config.yaml of {folder}: the config it was trained under"]
    steps = []
    stale = [f.path for f in report.findings if f.state == "leftover"]
    broken = [p for p in outputs if report.state_of(p) == "broken"]
    lacking = [p for p in outputs if report.state_of(p) != "ok"]
    tables = [f.path for f in report.findings if f.state == "broken" and f.path.parent.name == EVAL]
    if lacking and state != "ok":
        if isinstance(problem, CheckpointVersionError):
            return [f"finish it with the sosrl version that wrote {folder / CHECKPOINT}"]
        if any(p.exists() for p in outputs):
            return [
                f"none: its outputs come from the final checkpoint, and {folder / CHECKPOINT} "
                "is gone or broken; train it again as a new run"
            ]
        broken = [*broken, *([folder / CHECKPOINT] if state == "broken" else [])]
    if stale or broken:
        steps.append("rm -f " + " ".join(shlex.quote(str(p)) for p in [*stale, *broken]))
    if lacking:
        steps.append(f"sosrl train --resume {shlex.quote(str(folder))}")
    steps += [f"sosrl eval {shlex.quote(str(t.parent.parent))} --force" for t in tables]
    return steps


def _busy(folder: Path) -> bool:
    """Whether a training holds ``folder`` now (its lock, :func:`training_lock`)."""
    try:
        with training_lock(folder):
            return False
    except InputError:
        return True


def _outputs(report: Report, run_dir: Path, cfg: ExperimentConfig) -> None:
    report.add(run_dir / EPISODES, lambda: load_episodes(run_dir / EPISODES, cfg.train.runs))
    report.add(run_dir / NETWORKS, lambda: read_networks(run_dir / NETWORKS, cfg))
    report.add(run_dir / TRAJECTORY, lambda: _png(run_dir / TRAJECTORY))
    report.add(run_dir / SUMMARY, lambda: read_summary(run_dir / SUMMARY, cfg))
    table = run_dir / EVAL / f"{EVAL_TABLE}.json"
    report.add(table, lambda: read_eval_table(run_dir), optional=True)


def _png(path: Path) -> None:
    with open(path, "rb") as f:
        if f.read(len(PNG)) != PNG:
            raise InputError(f"{path}: not a PNG picture")


def _leftovers(report: Report, folder: Path) -> None:
    """The temporary files of writes cut short, by processes that are gone."""
    for where in (folder, folder / EVAL):
        names = sorted({n for p in where.glob(".*.tmp") for n in _written_names(p)})
        for tmp in sorted(stale_temporaries(where, names)):
            report.findings.append(Finding(tmp, "leftover", "a write cut short"))


def _written_names(tmp: Path) -> list[str]:
    """The file a temporary file ``.NAME.PID-HEX.tmp`` was written for: NAME."""
    stem = tmp.name[1:].removesuffix(".tmp")
    name, _, tag = stem.rpartition(".")
    return [name] if name and "-" in tag else []


def _study(study_dir: Path) -> Report:
    report = Report("study", study_dir)
    record = report.add(study_dir / STUDY_RECORD, lambda: _study_record(study_dir))
    remove: list[Path] = []
    for folder in pack_dirs(study_dir):
        if _busy(folder):
            report.findings.append(Finding(folder, "busy", "a training holds it now"))
            continue
        report.add(folder / PACK_RECORD, lambda d=folder: read_pack_record(d))
        _leftovers(report, folder)
    for cell_dir in cell_dirs(study_dir):
        report.add(cell_dir / CELL_VALUES, lambda d=cell_dir: load_yaml(d / CELL_VALUES, False))
        before = len(report.findings)
        if _busy(cell_dir):
            report.findings.append(Finding(cell_dir, "busy", "a training holds it now"))
            continue
        state = cell_state(cell_dir)
        if state != "done" and not (cell_dir / SUMMARY).exists():
            if (cell_dir / CONFIG).exists():
                report.add(cell_dir / CONFIG, lambda d=cell_dir: read_run_config(d / CONFIG))
            report.findings.append(Finding(cell_dir, "unfinished", state))
        else:
            cfg = report.add(cell_dir / CONFIG, lambda d=cell_dir: read_run_config(d / CONFIG))
            if cfg is not None:
                _outputs(report, cell_dir, cfg)
        _leftovers(report, cell_dir)
        found = report.findings[before:]
        remove += [f.path for f in found if f.state == "leftover"]
        bad = [f.path for f in found if f.state in ("missing", "broken")]
        # A cell is done when its summary and its table exist: what must be made again goes,
        # and the rerun resumes the cell from its checkpoint, or trains it again (the same
        # numbers: it is seeded, and packing changes nothing).
        marks = [cell_dir / SUMMARY, cell_dir / EVAL / f"{EVAL_TABLE}.json"]
        if any(p.name in FINAL_OUTPUTS for p in bad):
            remove += [p for p in [*bad, *marks] if p.exists() and p.name != CONFIG]
        elif bad and bad[0].parent.name == EVAL:
            remove += [p for p in bad if p.exists()]
    if any(f.state != "ok" for f in report.findings if f.path.name == CONFIG):
        report.repairs.append("restore each broken config.yaml (or remove its cell's folder)")
    if remove:
        report.repairs.append(
            "rm -f " + " ".join(shlex.quote(str(p)) for p in dict.fromkeys(remove))
        )
    if record is None:
        report.repairs.append(f"restore {study_dir / STUDY_RECORD}")
    elif not report.healthy and not any(f.state == "busy" for f in report.findings):
        report.repairs.append(_rerun(study_dir, record))
    return report


def _study_record(study_dir: Path) -> dict[str, Any]:
    record = load_yaml(study_dir / STUDY_RECORD, empty_ok=False)
    try:
        from_dict(StudyConfig, record["study"], prefix="study")
        scale, overrides = str(record["scale"]), [str(o) for o in record["overrides"]]
    except (KeyError, TypeError, ConfigError) as err:
        raise InputError(f"{study_dir / STUDY_RECORD}: not a study record ({err})") from None
    return {"name": record["study"]["name"], "scale": scale, "overrides": overrides}


def _rerun(study_dir: Path, record: dict[str, Any]) -> str:
    """The command that continues the study: its preset's name, or ``STUDY.yaml`` for the
    study file it was started from (the study directory does not record where that lies)."""
    name = record["name"]
    source = name if (preset_dir() / "studies" / f"{name}.yaml").is_file() else "STUDY.yaml"
    words = [
        source,
        "--scale",
        record["scale"],
        "--out",
        str(study_dir.parent),
        *record["overrides"],
    ]
    return "sosrl study " + " ".join(shlex.quote(w) for w in words)


def _without_path(message: str, path: Path) -> str:
    """A loader's message without the path it starts with (the report shows it already)."""
    for prefix in (f"{path}: ", f"{path.name}: "):
        if message.startswith(prefix):
            return message[len(prefix) :]
    return message


def format_report(report: Report) -> str:
    """The report as lines: each file that is not ``ok``, a count, then the repairs."""
    lines = [f"{report.kind} directory {report.folder}"]
    ok = sum(f.state == "ok" for f in report.findings)
    for f in report.findings:
        if f.state != "ok":
            where = (
                f.path.relative_to(report.folder)
                if f.path.is_relative_to(report.folder)
                else f.path
            )
            detail = f": {f.detail}" if f.detail else ""
            lines.append(f"  {f.state:<8} {where}{detail}")
    lines.append(f"  {ok} of {len(report.findings)} files ok")
    if report.healthy:
        lines.append("nothing to repair")
    else:
        lines.append("to repair:" if report.repairs else "nothing sosrl can repair")
        lines += [f"  {step}" for step in report.repairs]
    return "\n".join(lines)
