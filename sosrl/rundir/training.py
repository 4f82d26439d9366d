"""A training into run directories: what ``sosrl train`` and the study runner both call.

:func:`train_run` opens the run's TensorBoard writer, trains with checkpoints in the directory
(:func:`sosrl.trainers.train`), and writes the outputs (:mod:`sosrl.rundir.outputs`). With
``resume`` it continues from the directory's checkpoint, and TensorBoard drops what was logged
after that checkpoint, so nothing is counted twice.

:func:`train_runs` trains several cells as one pack (:mod:`sosrl.trainers.pack`): each cell's
run directory gets its outputs and TensorBoard logs exactly as if it had trained alone; the
pack's checkpoint and its throughput log go to a pack directory of their own.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from sosrl.errors import WriteError
from sosrl.experiment import ExperimentConfig
from sosrl.rundir.layout import CHECKPOINT, TENSORBOARD, remove_leftovers, training_lock
from sosrl.rundir.outputs import write_outputs
from sosrl.trainers.checkpoint import check_belongs, checkpoint_step
from sosrl.trainers.hooks import EvalHook
from sosrl.trainers.loop import TrainResult
from sosrl.trainers.loop import train_pack as train_pack_of
from sosrl.trainers.pack import Pack
from sosrl.viewing.video import VideoHook, require_video_writer


def train_run(
    cfg: ExperimentConfig,
    run_dir: str | Path,
    *,
    resume: bool = False,
    progress: bool = False,
    hooks: Sequence[EvalHook] = (),
) -> TrainResult:
    """Train ``cfg`` into ``run_dir`` (made by :func:`~sosrl.rundir.create_run_dir`, or
    holding the checkpoint to resume) and write its outputs; returns the training's result."""
    run_dir = Path(run_dir)
    (result,) = train_runs([(cfg, run_dir)], run_dir, resume=resume, progress=progress, hooks=hooks)
    return result


def train_runs(
    cells: Sequence[tuple[ExperimentConfig, str | Path]],
    pack_dir: str | Path,
    *,
    resume: bool = False,
    progress: bool = False,
    hooks: Sequence[EvalHook] = (),
) -> list[TrainResult]:
    """Train the cells ``(config, run directory)`` as one pack, with the pack's checkpoint in
    ``pack_dir`` (a cell's own run directory when it trains alone), and write every cell's
    outputs; returns each cell's result."""
    from torch.utils.tensorboard import SummaryWriter

    pack_dir = Path(pack_dir)
    run_dirs = [Path(d) for _, d in cells]
    checkpoint = pack_dir / CHECKPOINT
    with ExitStack() as stack:
        stack.enter_context(training_lock(pack_dir))
        if resume:  # before the writers open: their start markers would purge the history
            check_belongs(checkpoint, [cfg for cfg, _ in cells])
        for folder in dict.fromkeys([pack_dir, *run_dirs]):
            remove_leftovers(folder, fresh=not resume)
        purge = tensorboard_start(checkpoint, resume)

        def writer(folder: Path) -> _OpenedOnUse:
            logs = folder / TENSORBOARD
            opened = _OpenedOnUse(lambda: SummaryWriter(str(logs), purge_step=purge), logs)
            stack.callback(opened.close)
            return opened

        loggers = [writer(d) for d in run_dirs]
        pack_logger = None if pack_dir in run_dirs else writer(pack_dir)
        if any(cfg.train.eval_video for cfg, _ in cells):  # films the cells that ask for it
            require_video_writer("train.eval_video")  # e.g. a cluster worker without moviepy
            hooks = [*hooks, VideoHook()]
        results = train_pack_of(
            Pack(tuple(cfg for cfg, _ in cells)),
            checkpoint=checkpoint,
            resume=resume,
            progress=progress,
            loggers=loggers,
            pack_logger=pack_logger,
            hooks=hooks,
        )
        for (cfg, _), run_dir, result, logger in zip(
            cells, run_dirs, results, loggers, strict=True
        ):
            write_outputs(result, cfg, run_dir, logger)
    return results


def tensorboard_start(checkpoint: str | Path, resume: bool) -> int:
    """The ``purge_step`` of a run's TensorBoard writer: 0 for a new run; for a resumed one the
    step after its ``checkpoint``, so that what was logged after the checkpoint (trained and
    logged again) is dropped.

    A new run passes 0 rather than None so that its writer, too, marks where it starts
    (``SessionLog.START``): TensorBoard's plugin reader, which its UI uses, takes the first start
    of a run as its beginning and only a later one as a restart to purge after.
    """
    return checkpoint_step(checkpoint) + 1 if resume else 0


class _OpenedOnUse:
    """A TensorBoard writer made at its first use: nothing is written into a run's ``tb/``
    before the training has built and its checkpoint has loaded (a checkpoint that does not
    fit is refused with the directory as it was). A write the file system refuses (a full
    disk) is a :class:`~sosrl.errors.WriteError` naming the log folder, whichever of the
    writer's calls meets it."""

    def __init__(self, make: Callable[[], Any], folder: Path):
        self._make, self._folder, self._writer = make, folder, None

    def __getattr__(self, name: str) -> Any:
        if self._writer is None:
            _quiet_writer_threads()
            self._writer = self._refused(self._make)
        attr = getattr(self._writer, name)
        if not callable(attr):
            return attr
        return lambda *args, **kwargs: self._refused(attr, *args, **kwargs)

    def _refused(self, call: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        try:
            return call(*args, **kwargs)
        except OSError as err:
            raise WriteError(self._folder, err) from None

    def close(self) -> None:
        if self._writer is not None:
            self._refused(self._writer.close)


def _quiet_writer_threads() -> None:
    """Keep TensorBoard's writer threads from printing a refused write. Such a thread stores
    the ``OSError`` and re-raises it, so Python prints its traceback as the thread ends, while
    the writer's next call raises the same error in the training's thread, where it becomes
    the one-line :class:`~sosrl.errors.WriteError`. Installed once a process, in front of
    whatever hook there is; every other thread's exception is printed as before."""
    global _quieted
    if _quieted:
        return
    previous = threading.excepthook

    def hook(args: threading.ExceptHookArgs) -> None:
        writer_thread = type(args.thread).__name__ == "_AsyncWriterThread"
        if writer_thread and args.exc_type is not None and issubclass(args.exc_type, OSError):
            return
        previous(args)

    threading.excepthook = hook
    _quieted = True


_quieted = False
