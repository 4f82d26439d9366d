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

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sosrl.config import ConfigError, from_dict, load_yaml
from sosrl.errors import InputError
from sosrl.rundir.layout import (
    CHECKPOINT,
    CONFIG,
    EPISODES,
    EVAL,
    EVAL_TABLE,
    NETWORKS,
    PACK_RECORD,
    SUMMARY,
    TRAJECTORY,
    read_pack_record,
)
from sosrl.rundir.read import read_eval_table, read_networks, read_run_config, read_summary
from sosrl.studies.config import CELL_VALUES, STUDY_RECORD, StudyConfig
from sosrl.studies.units import cell_state
from sosrl.trainers.checkpoint import check_belongs
from sosrl.trainers.config import ExperimentConfig
from sosrl.trainers.episodes import load_episodes

PNG = b"\x89PNG\r\n\x1a\n"
ANOTHER_CONFIG = "(config.yaml edited)"
MISMATCH = "was trained under another config"


@dataclass(frozen=True)
class Finding:
    """One artefact's state: ``ok``, ``missing``, ``broken``, ``leftover`` (the temporary
    file of a write cut short) or, for a study's cell, ``unfinished``."""

    path: Path
    state: str
    detail: str = ""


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
        except InputError as err:
            self.findings.append(Finding(path, "broken", _without_path(str(err), path)))
            return None
        self.findings.append(Finding(path, "ok"))
        return value if value is not None else True


def examine(folder: Path) -> Report:
    """Check the run, pack or study directory ``folder`` (see the module docstring)."""
    if (folder / STUDY_RECORD).is_file():
        return _study(folder)
    if (folder / PACK_RECORD).is_file():
        return _pack(folder)
    if (folder / CONFIG).is_file():
        report = Report("run", folder)
        problems = _run(report, folder, own_checkpoint=True)
        if problems:
            report.repairs += _run_repairs(folder, problems)
        return report
    raise ConfigError("DIR", str(folder), "not a run, pack or study directory")


def _run(report: Report, run_dir: Path, own_checkpoint: bool) -> set[str]:
    """Check a run directory's files into ``report``; returns the names of its files that are
    missing or broken (the checkpoint of a finished run is not needed)."""
    before = len(report.findings)
    cfg = report.add(run_dir / CONFIG, lambda: read_run_config(run_dir / CONFIG))
    if cfg is None:
        return {CONFIG}
    if own_checkpoint:
        report.add(run_dir / CHECKPOINT, lambda: check_belongs(run_dir / CHECKPOINT, [cfg]))
    _outputs(report, run_dir, cfg)
    _leftovers(report, run_dir)
    bad = {f.path.name for f in report.findings[before:] if f.state != "ok"}
    if any(f.detail.startswith(MISMATCH) for f in report.findings[before:]):
        bad.add(ANOTHER_CONFIG)  # config.yaml was edited: restore it, keep the checkpoint
    finished = SUMMARY not in bad and not bad & {EPISODES, NETWORKS, TRAJECTORY}
    if finished and CHECKPOINT in bad and not (run_dir / CHECKPOINT).exists():
        report.findings = [f for f in report.findings if f.path != run_dir / CHECKPOINT]
        bad.discard(CHECKPOINT)  # only a resume needs it
    return bad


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
    for tmp in sorted([*folder.glob(".*.tmp"), *folder.glob(f"{EVAL}/.*.tmp")]):
        report.findings.append(Finding(tmp, "leftover", "a write cut short"))


def _run_repairs(run_dir: Path, bad: set[str]) -> list[str]:
    """The commands that complete or restore a run directory alone: a resume makes every
    output that is missing from the checkpoint (or trains again from the beginning when there
    is none), so what is broken is removed first."""
    if CONFIG in bad or ANOTHER_CONFIG in bad:
        return [f"restore {run_dir / CONFIG}: the config the run was trained under"]
    table = f"{EVAL_TABLE}.json"
    outputs = bad & {EPISODES, NETWORKS, TRAJECTORY, SUMMARY}
    steps = []
    remove = [n for n in sorted(bad - {table}) if (run_dir / n).exists()]
    if remove:
        steps.append("rm -f " + " ".join(str(run_dir / n) for n in remove))
    if outputs or (CHECKPOINT in bad and SUMMARY in bad):
        steps.append(f"sosrl train --resume {run_dir}")
    if table in bad:
        steps.append(f"sosrl eval {run_dir} --force")
    return steps


def _pack(pack_dir: Path) -> Report:
    report = Report("pack", pack_dir)
    run_dirs = report.add(pack_dir / PACK_RECORD, lambda: read_pack_record(pack_dir))
    if run_dirs is None:
        report.repairs.append(f"restore {pack_dir / PACK_RECORD}")
        return report
    bad = set()
    configs = []
    for run_dir in run_dirs:
        bad |= _run(report, run_dir, own_checkpoint=False)
        if (run_dir / CONFIG).is_file() and CONFIG not in bad:
            configs.append(read_run_config(run_dir / CONFIG))
    if len(configs) == len(run_dirs):
        report.add(pack_dir / CHECKPOINT, lambda: check_belongs(pack_dir / CHECKPOINT, configs))
    _leftovers(report, pack_dir)
    if (
        CONFIG in bad
        or ANOTHER_CONFIG in bad
        or any(f.detail.startswith(MISMATCH) for f in report.findings)
    ):
        report.repairs.append("restore the config.yaml of each run listed above")
    elif not report.healthy:
        # A resume makes every missing output of the pack's runs; what is broken goes first.
        broken = [f.path for f in report.findings if f.state in ("broken", "leftover")]
        tables = [p for p in broken if p.parent.name == EVAL]
        if set(broken) - set(tables):
            report.repairs.append("rm -f " + " ".join(str(p) for p in broken if p not in tables))
        if bad - {f"{EVAL_TABLE}.json"} or not (pack_dir / CHECKPOINT).is_file():
            report.repairs.append(f"sosrl train --resume {pack_dir}")
        report.repairs += [f"sosrl eval {p.parent.parent} --force" for p in tables]
    return report


def _study(study_dir: Path) -> Report:
    report = Report("study", study_dir)
    record = report.add(study_dir / STUDY_RECORD, lambda: _study_record(study_dir))
    for cell_dir in sorted((study_dir / "cells").glob("*")):
        if not cell_dir.is_dir():
            continue
        report.add(cell_dir / CELL_VALUES, lambda d=cell_dir: load_yaml(d / CELL_VALUES, False))
        state = cell_state(cell_dir)
        if state in ("new", "started", "resumable") and not (cell_dir / SUMMARY).exists():
            if state != "new":
                report.add(cell_dir / CONFIG, lambda d=cell_dir: read_run_config(d / CONFIG))
            report.findings.append(Finding(cell_dir, "unfinished", state))
            _leftovers(report, cell_dir)
            continue
        bad = _run(report, cell_dir, own_checkpoint=False)
        if CONFIG in bad:
            continue
        # A cell is done when its summary and its table exist: remove what must be made again
        # (the rerun resumes the cell from its checkpoint, or starts it again).
        marks = [cell_dir / SUMMARY, cell_dir / EVAL / f"{EVAL_TABLE}.json"]
        if bad & {EPISODES, NETWORKS, TRAJECTORY, SUMMARY}:
            remove = [str(m) for m in marks if m.exists()]
        else:
            remove = [str(marks[1])] if f"{EVAL_TABLE}.json" in bad and marks[1].exists() else []
        if remove:
            report.repairs.append("rm -f " + " ".join(remove))
    for pack_dir in sorted((study_dir / "packs").glob("*")):
        report.add(pack_dir / PACK_RECORD, lambda d=pack_dir: read_pack_record(d))
        _leftovers(report, pack_dir)
    if any(f.state != "ok" for f in report.findings if f.path.name == CONFIG):
        report.repairs.insert(0, "restore each broken config.yaml (or remove its cell's folder)")
    if not report.healthy and record is not None:
        report.repairs.append(_rerun(study_dir, record))
    elif record is None:
        report.repairs.append(f"restore {study_dir / STUDY_RECORD}")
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
    """The command that continues the study (STUDY: its YAML file, or its preset's name)."""
    overrides = "".join(f" {o}" for o in record["overrides"])
    parent = study_dir.parent
    return f"sosrl study {record['name']} --scale {record['scale']} --out {parent}{overrides}"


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
