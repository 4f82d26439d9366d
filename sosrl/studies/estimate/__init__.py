"""``sosrl study STUDY --estimate``: the wall time and peak memory of a study on this machine,
predicted from a short calibration, with nothing written.

The study is planned as a run would plan it — :func:`~sosrl.studies.runner.planned` (the cells,
checked against a study directory that exists), :func:`~sosrl.studies.units.plan_trainings`
(the packs, sized for the workers, largest first) and the runner's filter of the trainings that
have work left — and then each training is priced:

* **Training.** The pack's learner is built (:func:`~sosrl.trainers.learner.build_learner`,
  eager) and stepped with :func:`~sosrl.trainers.loop.step_learner` until its memories hold a
  mini-batch, then for :data:`CALIBRATION_STEPS` env steps (at most
  :data:`CALIBRATION_SECONDS`), every one with an update, each phase timed by
  :class:`~sosrl.bench.breakdown.PhaseClock`: the acting part (collector, policy, env, replay
  write, episode log, target copy) and the update (draw and gradient step). A training of ``S``
  env steps costs its build, ``S`` × acting and one update for every env step ``t`` with ``t >
  train.learning_starts``, ``t % train.learn_every == 0`` and a mini-batch in the memories — the
  trainer's own schedule. Packs of identical calibrations (the same cells, runs, task and
  training settings, up to the budget and schedule fields that the calibration sets itself)
  are calibrated once.
* **Env steps a run.** With ``train.env_steps``, that budget (exact) unless the episode budget
  ends the run first; without it, ``train.episodes`` × the mean episode length of the
  calibration's episodes (run-steps over episodes ended: ε at its start, nearly random
  actions), and at most ``train.episodes`` × the time limit (the upper figure printed). How
  those episodes ended says which way it errs (:attr:`CellEstimate.mark`): mostly in
  collisions, low (trained teams avoid them and last longer); mostly at the time limit, high;
  both ways, either. A pack trains until its slowest cell is done.
* **Compiled trainings** (``train.compile``) are calibrated eagerly: compiling takes tens of
  seconds a shape here, longer than the rest of the calibration. Their step time is divided by
  the compiled-over-eager speed-up that ``sosrl bench`` measured (:data:`COMPILED_SPEEDUP`,
  interpolated in log R), and :data:`COMPILE_SECONDS` are added to every training.
* **Tests.** Every test episode batch — the greedy test that ends a training, the evaluation
  hooks (``train.eval_every``), and the study's ``eval`` section (noise levels × team sizes,
  the network sets split into batches as :func:`~sosrl.rollouts.transfer.transfer_test`
  splits them) — is priced at its step cap (a batch plays until its slowest episode ends) with
  a per-step time measured by :func:`~sosrl.rollouts.episode.play` on an env of the same worlds
  and agents, every world stepped (``compact=False``), plus the env's build and reset: an upper
  bound, and a loose one where most episodes end early (a test's batch stops stepping the
  worlds whose episode has ended once half have). So is the number of network
  sets, ``min(eval.sets, runs)`` (box-pushing tests only the runs that passed their greedy
  test).
* **Memory.** A training's peak RSS is the process's RSS before any calibration, plus
  :func:`~sosrl.trainers.memory.memory_parts` for its runs (the estimate that sizes packs), plus
  what the calibration's RSS grew by beyond that estimate of its own learner (the env, the
  collector, TorchRL's buffers); a test's is the RSS growth of its calibration (deployed
  weights, the env). A study's peak: the largest training's alone (or on a remote cluster's
  worker), or with K local workers the most that the simulated schedule holds at once, plus
  every idle worker's base.
* **Wall time.** One training after another in this process; with K workers
  (``--cluster``), list scheduling in the runner's order (:func:`schedule`), each training's
  times multiplied by ``K × threads / cores`` where that exceeds 1 (a local cluster's workers
  share this machine's cores).

Left out: the driver's start-up, a Dask cluster's start, TensorBoard writes, checkpoint writes
and the episode videos (``train.eval_video``, TensorBoard's video with moviepy).

The modules, in the order they run: :mod:`~sosrl.studies.estimate.study` (the plan, and the
study's totals), :mod:`~sosrl.studies.estimate.calibrate` (the calibrations),
:mod:`~sosrl.studies.estimate.price` (a training's prediction),
:mod:`~sosrl.studies.estimate.schedule` (the workers and the schedule) and
:mod:`~sosrl.studies.estimate.table` (the notes and the printed table).
"""

from sosrl.studies.estimate.calibrate import (
    CALIBRATION_SECONDS,
    CALIBRATION_STEPS,
    Calibrator,
    TestCalibration,
    TrainingCalibration,
    calibration_config,
    rss_bytes,
)
from sosrl.studies.estimate.price import (
    COMPILE_SECONDS,
    COMPILED_SPEEDUP,
    CellEstimate,
    StudyEstimate,
    TrainingEstimate,
    cell_steps,
    compiled_speedup,
    updates_in,
)
from sosrl.studies.estimate.schedule import (
    Slot,
    Workers,
    local_cluster,
    makespan,
    peak_at_once,
    schedule,
)
from sosrl.studies.estimate.study import estimate_study
from sosrl.studies.estimate.table import format_estimate

__all__ = [
    "CALIBRATION_SECONDS",
    "CALIBRATION_STEPS",
    "COMPILED_SPEEDUP",
    "COMPILE_SECONDS",
    "Calibrator",
    "CellEstimate",
    "Slot",
    "StudyEstimate",
    "TestCalibration",
    "TrainingCalibration",
    "TrainingEstimate",
    "Workers",
    "calibration_config",
    "cell_steps",
    "compiled_speedup",
    "estimate_study",
    "format_estimate",
    "local_cluster",
    "makespan",
    "peak_at_once",
    "rss_bytes",
    "schedule",
    "updates_in",
]
