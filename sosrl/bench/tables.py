"""Markdown tables of a ``sosrl bench --json`` file: what ``docs/performance.md`` is made of.

``sosrl bench --tables FILE.json`` prints them for a file written earlier, so that a page of
figures is always the rendering of a recorded run — its date, machine and command in the header
— and never figures copied by hand.
"""

from __future__ import annotations

from typing import Any

from sosrl.bench.breakdown import PHASES
from sosrl.bench.training import LEARNERS, row_name

ROW_LABELS = {
    "stock_torchrl": "stock TorchRL IQL",
    "sosrl": "sosrl",
    "sosrl_compiled": "sosrl, compiled",
    "floor": "floor",
    "floor_compiled": "floor, compiled",
    "study_packed": "5 W_f cells packed",
    "study_one_by_one": "5 W_f cells one by one",
    "study_packed_compiled": "5 W_f cells packed, compiled",
    "study_one_by_one_compiled": "5 W_f cells one by one, compiled",
}
ROW_LABELS |= {  # the rows of --learners: each learner's trainer, and the floor timed with it
    row_name(base, learner, compiled): label + f", {learner}" + (", compiled" * compiled)
    for base, label in (("sosrl", "sosrl"), ("floor", "floor, beside sosrl"))
    for learner in LEARNERS
    for compiled in (False, True)
}


def markdown(payload: dict[str, Any]) -> str:
    """All tables of one bench run: its provenance, the envs, training and the breakdown."""
    parts = [provenance(payload["meta"])]
    rows = payload["results"]
    if any(r["kind"] == "env" for r in rows):
        parts.append(env_table(rows))
    if any(r["kind"] == "train" for r in rows):
        parts.append(train_table(rows))
    if any(r["name"].startswith("study") for r in rows):
        parts.append(study_table(rows, payload))
    if payload.get("breakdown"):
        parts.append(breakdown_table(payload["breakdown"]))
    if payload.get("schedule"):
        parts.append(schedule_table(payload["schedule"], payload["results"]))
    if payload.get("against"):
        parts.append(against_table(payload["against"]))
    return "\n\n".join(parts) + "\n"


def provenance(meta: dict[str, Any]) -> str:
    """Date, machine, versions and the command of the run."""
    machine = meta.get("processor") or meta.get("machine") or "unknown processor"
    if meta.get("cuda"):
        machine += f", {meta['cuda']}"
    lines = [
        f"- date: {meta.get('date', 'unknown')}",
        f"- machine: {machine} ({meta.get('machine', '')}), {meta.get('threads', '?')} thread(s)",
        f"- torch {meta.get('torch', '?')}" + (", quick timings" if meta.get("quick") else ""),
    ]
    if meta.get("command"):
        lines.append(f"- command: `{meta['command']}`")
    return "\n".join(lines)


def env_table(rows: list[dict[str, Any]]) -> str:
    """Env-steps/s of every env bench and world count, beside the bare arithmetic (the same
    pure functions on plain tensors, eager) and their ratio (1.0: the env's shell is free)."""
    lines = [
        "| env | worlds | env-steps/s | bare steps/s | bare / env |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in (r for r in rows if r["kind"] == "env"):
        lines.append(
            f"| {r['name']} | {r['num_envs']:,} | {_int(r['env_steps_per_s'])} "
            f"| {_int(r['bare_steps_per_s'])} | {r['overhead']:.2f} |"
        )
    return "Environments, env-steps/s (random actions, stepped as a collector does):\n\n" + (
        "\n".join(lines)
    )


def train_table(rows: list[dict[str, Any]]) -> str:
    """Run-steps/s and ms per step of every training row; sosrl's against the stock loop and
    against the floor of the same R, compiled alike (the compiled trainer against the compiled
    floor where the run has one)."""
    train = [r for r in rows if r["kind"] == "train" and not r["name"].startswith("study")]
    stock = next((r for r in train if r["name"] == "stock_torchrl"), None)
    floors = {
        (r.get("task"), r["name"], r["runs"]): r for r in train if r["name"].startswith("floor")
    }
    lines = [
        "| | task, N | runs | run-steps/s | ms per step | vs stock | floor time / sosrl time |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for r in train:
        versus = fraction = ""
        task = r.get("task", "box_pushing")
        if r["name"].startswith("sosrl"):
            if stock is not None and task == "box_pushing":
                versus = f"{r['run_steps_per_s'] / stock['run_steps_per_s']:.1f}"
            alike = r["name"].replace("sosrl", "floor")
            floor = floors.get((r.get("task"), alike, r["runs"])) or floors.get(
                (r.get("task"), "floor", r["runs"])
            )
            if floor is not None:
                fraction = f"{floor['ms_per_step'] / r['ms_per_step']:.2f}"
        label = ROW_LABELS.get(r["name"], r["name"])
        lines.append(
            f"| {label} | {task}, {r['agents']} | {r['runs']} | {_int(r['run_steps_per_s'])} "
            f"| {r['ms_per_step']:.2f} | {versus} | {fraction} |"
        )
    return "Training, run-steps/s (env steps × runs, each with one update of every agent):\n\n" + (
        "\n".join(lines)
    )


def study_table(rows: list[dict[str, Any]], payload: dict[str, Any]) -> str:
    """The study row: five W_f cells packed into one training, and one after another."""
    lines = ["| | runs in all | run-steps/s | ms per step |", "|---|---:|---:|---:|"]
    for r in (r for r in rows if r["name"].startswith("study")):
        lines.append(
            f"| {ROW_LABELS.get(r['name'], r['name'])} | {r['runs']} "
            f"| {_int(r['run_steps_per_s'])} | {r['ms_per_step']:.2f} |"
        )
    speedups = [
        f"`{key}` = {payload[key]:.2f}"
        for key in ("packed_speedup", "packed_speedup_compiled")
        if key in payload
    ]
    title = "A study's cells, packed or one by one (box-pushing, W_f ∈ {0, 0.1, 1, 10, 100}):"
    return title + "\n\n" + "\n".join(lines) + "\n\n" + ", ".join(speedups)


def breakdown_table(steps: list[dict[str, Any]]) -> str:
    """One trainer step, phase by phase, in ms (``--breakdown``)."""
    head = [ROW_LABELS.get(b["name"], b["name"]) for b in steps]
    lines = [
        "| phase | " + " | ".join(head) + " |",
        "|---|" + "---:|" * len(steps),
    ]
    for phase, meaning in PHASES.items():
        values = " | ".join(f"{b['phases_ms'][phase]:.2f}" for b in steps)
        lines.append(f"| {phase}: {meaning} | {values} |")
    for text, key in (
        ("outside the update", "outside_update_ms"),
        ("step, timed in turns with the floor", "step_ms"),
        ("floor (compiled alike)", "floor_ms"),
    ):
        lines.append(f"| **{text}** | " + " | ".join(f"{b[key]:.2f}" for b in steps) + " |")
    return f"One step at R = {steps[0]['runs']}, phase by phase, in ms:\n\n" + "\n".join(lines)


def schedule_table(modes: list[dict[str, Any]], rows: list[dict[str, Any]]) -> str:
    """The authors' schedule (``--schedule``): ms per env step of acting and of the whole
    schedule, each beside its floor, per mode (eager, compiled)."""
    head = ["compiled" if m["compiled"] else "eager" for m in modes]
    every = modes[0]["learn_every"]
    runs = next(r["runs"] for r in rows if r["kind"] == "schedule")
    lines = ["| ms per env step | " + " | ".join(head) + " |", "|---|" + "---:|" * len(modes)]
    for text, key in (
        ("acting (the trainer's step, no update)", "acting_ms"),
        ("acting's floor (its arithmetic on plain tensors)", "acting_floor_ms"),
        (f"TorchRL's collector alone (policy and env, {every} env steps a batch)", "collector_ms"),
        ("one update's floor (per update)", "update_floor_ms"),
        (f"**the schedule** (an update every {every} env steps)", "schedule_ms"),
        (f"the schedule's floor (acting's + update's / {every})", "schedule_floor_ms"),
        (
            f"the schedule's floor with the collector (collector's + update's / {every})",
            "collector_bound_ms",
        ),
    ):
        if all(key in m for m in modes):  # files written before a row was added lack it
            lines.append(f"| {text} | " + " | ".join(f"{m[key]:.2f}" for m in modes) + " |")
    title = f"The authors' schedule (box_pushing_authors) at R = {runs}:"
    return title + "\n\n" + "\n".join(lines)


def against_table(against: dict[str, Any]) -> str:
    """The authors' schedule's trainer of two source trees timed in turns (``--against``)."""
    mode = "compiled" if against["compiled"] else "eager"
    lines = [
        "| tree | ms per env step |",
        "|---|---:|",
        f"| this: `{against['this']}`{_at(against.get('this_commit'))} "
        f"| {against['this_ms']:.2f} |",
        f"| against: `{against['against']}`{_at(against.get('against_commit'))} "
        f"| {against['against_ms']:.2f} |",
    ]
    runs = against["runs"]
    title = f"The authors' schedule's trainer of two trees, R = {runs}, {mode}, in turns:"
    ratio = (
        f"This tree is {against['speedup']:.2f}× as fast. A step 4× as fast as the other "
        f"tree's is {against['against_ms'] / 4:.2f} ms."
    )
    return title + "\n\n" + "\n".join(lines) + "\n\n" + ratio


def _at(commit: str | None) -> str:
    return f" at {commit}" if commit else ""


def _int(x: float) -> str:
    return f"{x:,.0f}"
