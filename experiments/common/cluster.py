"""Runs as cluster jobs through submitit: one job per run, on Slurm where sbatch exists and on submitit's local
executor otherwise. A job is runs.execute on its one run, so it keeps the record, lock, reuse and resume rules
of a launch in this process; the launcher submits only the runs without a record and not locked by another
launch, and waits for its jobs, so the report after it reads every record."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shlex
import shutil
import signal
import sys
import time
from collections import deque
from pathlib import Path

import submitit
from filelock import Timeout

from experiments.common.launch import stop_on_sigterm
from experiments.common.runs import _lock, execute, run_paths, work_owed
from experiments.common.spec import ROOT, Run


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--launcher", choices=("local", "submitit"), default="local",
                        help="local: the runs one after another in this process; submitit: one job per run")  # fmt: skip
    g = parser.add_argument_group("--launcher=submitit")
    g.add_argument("--submitit_executor", choices=("auto", "local"), default="auto",
                   help="auto: Slurm where sbatch exists, else submitit's local executor (jobs on this machine)")  # fmt: skip
    g.add_argument("--slurm_partition", default=None, help="Slurm partition (default: the cluster's)")
    g.add_argument("--slurm_time_min", type=int, default=180,
                   help="a job's time limit in minutes (the local executor's too); a job stopped at it or "
                   "preempted is requeued and its run goes on from its last checkpoint")  # fmt: skip
    g.add_argument("--cpus_per_task", type=int, default=1)
    g.add_argument(
        "--gpus_per_node", type=int, default=0, help="GPUs per job (with --pass --set policy.device=cuda)"
    )
    g.add_argument("--mem_gb", type=float, default=4.0, help="memory per job")
    g.add_argument("--max_parallel", type=int, default=None,
                   help="jobs in flight at once (default: every run on Slurm, cores / cpus_per_task locally)")  # fmt: skip
    g.add_argument("--deadline_min", type=float, default=None,
                   help="no job is submitted after this many minutes; the runs left wait for the next launch")  # fmt: skip
    g.add_argument(
        "--submitit_folder", type=Path, default=None, help="job logs and pickles (default <out>/submitit)"
    )


class RunJob(submitit.helpers.Checkpointable):
    """One run as a job (module-level, so it pickles by reference). Checkpointable: at its time limit or on
    preemption the job is requeued with the same arguments, and runs.execute resumes the run's checkpoint."""

    def __call__(self, args: argparse.Namespace, run: Run) -> list[dict]:
        if os.environ.get("SUBMITIT_EXECUTOR") == "local":
            # The launcher stops a local job by SIGTERM (its controller forwards it), which submitit ignores;
            # SIGINT, submitit's own cancel, is ignored from the start under a launcher in the background.
            signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
        return execute(args, [run])


def launch(opts: argparse.Namespace, plans: list[tuple[argparse.Namespace, list[Run]]]) -> dict:
    """Submit every (args, run) of `plans` still to run, one job each, and wait for them. `opts`: add_args'
    options and --out. Returns {"done": n, "busy": n, "submitted": n, "left": n, "no_record": [tags]}."""
    stop_on_sigterm()  # SIGTERM -> SystemExit: the finally below still stops the local jobs
    todo, count = [], {"done": 0, "busy": 0}
    for args, runs in plans:
        for run in runs:
            state = _state(args, run)
            if state == "todo":
                todo.append((args, run))
            else:
                count[state] += 1
                print(f"{_tag(run)}: {'done already' if state == 'done' else 'skipped, another launch is running it'}",
                      flush=True)  # fmt: skip
    todo.sort(key=lambda item: item[1].seed)  # seed-major over every plan: a stop leaves balanced seeds
    result = {**count, "submitted": 0, "left": 0, "no_record": []}
    print(
        f"[submitit] {len(todo)} runs to submit, {count['done']} done, {count['busy']} run elsewhere",
        flush=True,
    )
    if not todo:
        return result
    executor, cluster = _executor(opts)
    limit = opts.max_parallel or (
        len(todo) if cluster == "slurm" else (os.cpu_count() or 1) // opts.cpus_per_task
    )
    deadline = None if opts.deadline_min is None else time.monotonic() + 60 * opts.deadline_min
    queue, running = deque(todo), {}
    try:
        while queue or running:
            if deadline is not None and time.monotonic() > deadline and queue:
                print(
                    f"[submitit] past --deadline_min: {len(queue)} runs left for the next launch", flush=True
                )
                result["left"] = len(queue)
                queue.clear()
            while queue and len(running) < max(1, limit):
                args, run = queue.popleft()
                job = _submit(executor, cluster, args, run)
                running[job] = (args, run)
                result["submitted"] += 1
                print(f"{_tag(run)}: job {job.job_id} ({job.paths.stdout})", flush=True)
            for job in [j for j in running if j.done()]:
                args, run = running.pop(job)
                if not _finished(job, args, run):
                    result["no_record"].append(_tag(run))
            time.sleep(1 if cluster == "local" else 30)
    finally:
        if running and cluster == "local":  # local jobs are this launch's children: stop them with it
            for job in running:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(int(job.job_id), signal.SIGTERM)  # a local job's id is its controller's pid
            end = time.monotonic() + 60  # their runs' children stop before the caller reads the records
            while any(not job.done() for job in running) and time.monotonic() < end:
                time.sleep(1)
        elif running:
            print(f"[submitit] {len(running)} Slurm jobs go on; a rerun gathers their records", flush=True)
    return result


def _tag(run: Run) -> str:
    return f"{run.noise} / {run.setting} / {run.method.name} / {run.task} / seed {run.seed}"


def _record(args, run: Run) -> Path | None:
    """The run's record if it has one (its --out JSON or its --records copy)."""
    path, _ = run_paths(args.out, run)
    kept = run_paths(args.records, run)[0] if getattr(args, "records", None) else None
    return next((p for p in (path, kept) if p is not None and p.exists()), None)


def _done(args, run: Run) -> bool:
    """A record with nothing owed on it (a record whose --eval_modes / --rerun_for_modes work is owed is not
    done: a job does that work as execute would)."""
    record = _record(args, run)
    return record is not None and not work_owed(args, run, json.loads(record.read_text()))


def _state(args, run: Run) -> str:
    """done (_done), busy (its lock is held: another launch trains it) or todo."""
    if _done(args, run):
        return "done"
    lock = _lock(run_paths(args.out, run)[1])
    try:
        lock.acquire()
    except Timeout:
        return "busy"
    lock.release()
    return "todo"


def _finished(job, args, run: Run) -> bool:
    """Print how a finished job went; True if its run has a record now."""
    try:
        error = job.exception()
    except Exception as err:  # no result at all (killed, cancelled, node lost)
        error = err
    if _done(args, run):  # not a rerun that failed and left the earlier record behind
        print(f"{_tag(run)}: job {job.job_id} done, record written", flush=True)
        return True
    failed = run_paths(args.out, run)[0].with_suffix(".failed.txt")
    why = f"{type(error).__name__}: {str(error).strip().splitlines()[-1][:300]}" if error else "no record"
    print(f"{_tag(run)}: job {job.job_id} FAILED ({why}); see {failed if failed.exists() else job.paths.stdout}",
          flush=True)  # fmt: skip
    return False


def _executor(opts) -> tuple[submitit.AutoExecutor, str]:
    cluster = "slurm" if opts.submitit_executor == "auto" and shutil.which("sbatch") else "local"
    folder = Path(opts.submitit_folder or Path(opts.out) / "submitit")
    # Slurm: a folder per job (%j). Local: the one folder, made before any job starts: submitit's local controller
    # opens its log in the %j folder that the submitting process makes only after starting it, and on a loaded
    # machine it loses that race (FileNotFoundError: <pid>_0_log.out, the job never runs).
    executor = submitit.AutoExecutor(folder=folder / "%j" if cluster == "slurm" else folder, cluster=cluster)
    # A Slurm job unpickles RunJob from this checkout (PYTHONPATH, whichever checkout the venv installed) and
    # reads relative paths (--out, --records, --cache) as this launch does; a local one inherits both
    # (_submit), since a setup shell there would take the cancel signal in place of the job.
    setup = [f"cd {shlex.quote(os.getcwd())}", f"export PYTHONPATH={shlex.quote(_pythonpath())}"]
    # None, not 0, without GPUs: clusters without GPUs refuse --gpus-per-node=0
    executor.update_parameters(
        name="cqnas_run", timeout_min=opts.slurm_time_min, cpus_per_task=opts.cpus_per_task,
        gpus_per_node=opts.gpus_per_node or None, mem_gb=opts.mem_gb, stderr_to_stdout=True,
        slurm_partition=opts.slurm_partition, slurm_setup=setup,
    )  # fmt: skip
    return executor, cluster


def _pythonpath() -> str:
    return os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))


def _submit(executor, cluster: str, args, run: Run):
    if cluster != "local":
        return executor.submit(RunJob(), args, run)
    saved = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = _pythonpath()  # the local job's controller copies this environment
    try:
        return executor.submit(RunJob(), args, run)
    finally:
        if saved is None:
            os.environ.pop("PYTHONPATH")
        else:
            os.environ["PYTHONPATH"] = saved
