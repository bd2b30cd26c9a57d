"""Where a grid's jobs run: a local pool of processes or Ray, the next job chosen by
:class:`Schedule` whenever a worker frees; a job is :func:`rampbench.jobs.run_job`
either way, so a run is trained, evaluated and marked done the same way wherever it
runs."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path

from rampbench.files import mark_finished
from rampbench.jobs import ConditionJob, Job, JobResult, SeedBatchJob, TrainJob, run_job


class Schedule:
    """The order a grid's jobs start in. A condition job waits while the grid still has
    the training job that makes its run (a run not in the grid: it starts at once, and
    fails if the run is unfinished); a waiting condition job whose run has ended starts
    before any other job, so that a grid stopped part-way leaves its finished runs
    whole; every other job starts in the order given."""

    def __init__(self, jobs: Iterable[Job], root: Path) -> None:
        self.queue = list(jobs)
        self.root = root
        self.training: set[Path] = {
            folder for job in self.queue if isinstance(job, TrainJob | SeedBatchJob)
            for folder in _result_folders(job, root)
        }  # fmt: skip
        self._runs = {j: j.run_folder(root) for j in self.queue if isinstance(j, ConditionJob)}

    def _waits(self, job: Job) -> bool:
        return isinstance(job, ConditionJob) and self._runs[job] in self.training

    def next(self) -> Job | None:
        """The next job to start (taken off the queue), or None while every queued job
        waits for a training job that has not ended (or the queue is empty)."""
        ready = [j for j in self.queue if not self._waits(j)]
        if not ready:
            return None
        first = next((j for j in ready if isinstance(j, ConditionJob)), ready[0])
        self.queue.remove(first)
        return first

    def ended(self, job: Job) -> None:
        """``job`` ended (finished or failed): the condition jobs of its runs may start."""
        if isinstance(job, TrainJob | SeedBatchJob):
            self.training -= set(_result_folders(job, self.root))


def _skip_complete(
    jobs: list[Job], root: Path, on_result: Callable[[JobResult], None] | None
) -> tuple[list[JobResult], list[Job]]:
    """(a skipped result for each job already complete, reported; the jobs to run)."""
    results: list[JobResult] = []
    pending: list[Job] = []
    for job in jobs:
        if job.complete(root):
            results.append(JobResult(job, True, True, 0.0))
            if on_result:
                on_result(results[-1])
        else:
            pending.append(job)
    return results, pending


def run_local(
    jobs: list[Job],
    root: Path,
    workers: int = 2,
    on_result: Callable[[JobResult], None] | None = None,
) -> list[JobResult]:
    """Run jobs on a local pool of ``workers`` processes; results in completion order."""
    results, pending = _skip_complete(jobs, root, on_result)
    if not pending:
        return results
    schedule = Schedule(pending, root)

    def record(r: JobResult) -> None:
        schedule.ended(r.job)
        results.append(r)
        if on_result:
            on_result(r)

    if workers <= 1:
        while (job := schedule.next()) is not None:
            record(run_job(job, str(root)))
        return results
    spawn, me = get_context("spawn"), os.getpid()
    with ProcessPoolExecutor(max_workers=workers, mp_context=spawn, initializer=die_with_parent,
                             initargs=(me,)) as pool:  # fmt: skip
        running: dict[Future, Job] = {}
        while True:
            # one job per worker in flight, so that the next is chosen when a worker frees
            while len(running) < workers and (job := schedule.next()) is not None:
                running[pool.submit(run_job, job, str(root))] = job
            if not running:
                return results
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                job = running.pop(fut)
                try:
                    r = fut.result()
                except Exception as exc:  # noqa: BLE001 - a crashed worker is one failed job
                    r = JobResult(job, False, False, 0.0, f"worker died: {exc}")
                record(r)


def die_with_parent(parent: int) -> None:
    """A pool worker's first act: end when the process that started it ends. A worker
    outlives a killed parent otherwise, and goes on training its job's run folders while
    a resumed grid trains them again: two writers of one run. Linux's parent-death
    signal (SIGTERM; every write is atomic and a run resumes from its checkpoint);
    elsewhere nothing."""
    if sys.platform != "linux":
        return
    import ctypes
    import signal

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent:  # the parent ended before the signal was armed
        os._exit(1)


# -- Ray backend --------------------------------------------------------------------------
RAY_HINT = "the Ray backend needs Ray: pip install 'rampbench[ray]'"


# the resume state that a run trained by an older rampbench kept in its folder: never
# shipped with the folder (a training job ships its state with ``resume``)
_LEGACY_RESUME_FILES = ("checkpoint.pt", "best_policy.pt")
# where a packed folder's resume state travels (``resume_state.resume_folder`` at each end)
_RESUME_ARC = ".resume"


def _pack(root: Path, folders: list[Path], resume: bool = False) -> bytes:
    """Folders under ``root`` as tar.gz bytes, named relative to it; with ``resume``,
    each folder's resume state too (under ``.resume/<folder>``), so that an unfinished
    run resumes where it is unpacked."""
    import io
    import tarfile

    from rampbench.resume_state import resume_folder

    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for folder in folders:
            name = folder.relative_to(root).as_posix()
            listed = sorted(folder.rglob("*")) if folder.exists() else []
            files = [(p, p.relative_to(root).as_posix()) for p in listed
                     if p.name not in _LEGACY_RESUME_FILES]  # fmt: skip
            if resume:
                state = resume_folder(folder)
                files += [(p, f"{_RESUME_ARC}/{name}/{p.name}") for p in sorted(state.glob("*"))]
            for path, arcname in files:
                if path.is_file() and not path.name.endswith(".tmp"):
                    tar.add(path, arcname=arcname)
    return buf.getvalue()


def _unpack(data: bytes, root: Path) -> None:
    """What :func:`_pack` made, into ``root``; resume state into its runs' resume folders."""
    import io
    import shutil
    import tarfile

    from rampbench.resume_state import resume_folder

    root.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        tar.extractall(root, filter="data")
    shipped = root / _RESUME_ARC
    for path in sorted(shipped.rglob("*")) if shipped.is_dir() else []:
        if path.is_file():
            target = resume_folder(root / path.parent.relative_to(shipped)) / path.name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(path, target)
    shutil.rmtree(shipped, ignore_errors=True)


def _result_folders(job: Job, root: Path) -> list[Path]:
    """The folders a job writes: a seed batch's, one per seed."""
    if isinstance(job, SeedBatchJob):
        return [m.folder(root) for m in job.members]
    return [job.folder(root)]


def _state_folders(job: Job, root: Path) -> list[Path]:
    """What a job needs to start from: its own folders, or the run it evaluates."""
    return [job.run_folder(root)] if isinstance(job, ConditionJob) else _result_folders(job, root)


def ray_task(job: Job, state: bytes) -> tuple[JobResult, bytes]:
    """One job on a Ray worker: in a scratch root seeded with the job's folders and
    resume state (so an unfinished run resumes), returning its finished folders."""
    import tempfile

    from rampbench.resume_state import drop_resume_state

    with tempfile.TemporaryDirectory(prefix="rampbench-") as scratch:
        root = Path(scratch)
        try:
            if state:
                _unpack(state, root)
            result = run_job(job, str(root))
            if not result.ok:
                raise RuntimeError(f"{job.label()}: {result.message}")  # Ray retries, then reports
            return result, _pack(root, _result_folders(job, root))
        finally:  # the scratch root goes, and with it any state kept for its runs
            for folder in _state_folders(job, root):
                drop_resume_state(folder)


def run_ray(
    jobs: list[Job],
    root: Path,
    address: str | None = None,
    max_retries: int = 2,
    on_result: Callable[[JobResult], None] | None = None,
) -> list[JobResult]:
    """Run jobs as Ray tasks (a local Ray, or the cluster at ``address``) and collect
    their folders into ``root``; failed tasks are retried ``max_retries`` times, then
    reported. Results in completion order."""
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError(RAY_HINT) from exc
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    task = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=True)(ray_task)
    results, pending = _skip_complete(jobs, root, on_result)
    schedule = Schedule(pending, root)
    # as many tasks in flight as the cluster has CPUs: the next is chosen when one frees
    # (a condition job of a finished run before another training job)
    slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
    refs: dict = {}
    while True:
        while len(refs) < slots and (start := schedule.next()) is not None:
            state = _pack(root, _state_folders(start, root),
                          resume=not isinstance(start, ConditionJob))  # fmt: skip
            refs[task.remote(start, state)] = start
        if not refs:
            return results
        ready, _ = ray.wait(list(refs), num_returns=1)
        job = refs.pop(ready[0])
        try:
            result, folders = ray.get(ready[0])
            _unpack(folders, root)
            for folder in _result_folders(job, root):  # a local attempt's mark may be left
                mark_finished(folder)
        except Exception as exc:  # noqa: BLE001 - reported, never dropped
            message = str(exc).strip().splitlines()[-1] if str(exc).strip() else repr(exc)
            result = JobResult(job, False, False, 0.0, message)
        schedule.ended(job)
        results.append(result)
        if on_result:
            on_result(result)
