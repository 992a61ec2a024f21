"""Many scans: :func:`layermesh.pipeline` on each, one task per scan, on a Dask distributed
client or in a local process pool (docs/batch.md).

    import layermesh.batch
    results = layermesh.batch.run(["a.ply", "b.obj"], "out", faces=500)          # local processes
    results = layermesh.batch.run(scans, "/shared/out", client=Client("tcp://host:8786"))

Each scan goes to ``out_dir/<file stem>`` (a stem an earlier scan has gets ``-2``, ``-3``, ...,
as ``layermesh batch`` does). A failing scan becomes a result with its error; it never loses
the other scans' results. ``out_dir/batch.json`` lists every scan as ``layermesh batch``
writes it. Dask is imported only when a client is given; numpy stays the only dependency.
"""
from __future__ import annotations

import concurrent.futures
import json
import multiprocessing
import os
import pathlib
import re
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

from . import _pipeline_options, pipeline, version

__all__ = ["ScanResult", "run", "out_dirs"]

PathLike = Union[str, "os.PathLike[str]"]


@dataclass(frozen=True)
class ScanResult:
    """One scan of a batch. `report` is the full report.json (``PipelineReport.json``) when
    the run succeeded, else None and `error` is the library's message ("stage 'load': ...")
    or, for a task that died, what the scheduler said; `error_type` is the exception's class
    name (``IoError``, ``KilledWorker``, ...). `seconds`: the run's wall time where it ran."""

    scan: str
    out_dir: str
    report: Optional[Dict[str, Any]]
    error: Optional[str]
    error_type: Optional[str]
    seconds: float

    @property
    def ok(self) -> bool:
        return self.error is None

    @property
    def stage(self) -> Optional[str]:
        """The pipeline stage that failed (from the message), or None."""
        m = re.search(r"stage '([a-z_]+)'", self.error or "")
        return m.group(1) if m else None


def out_dirs(scans: Sequence[PathLike], out_dir: PathLike) -> List[str]:
    """Each scan's output directory, in order: ``out_dir/<stem>``, or ``<stem>-2``, ``-3``,
    ... when an earlier scan has the stem (horse.obj and horse.ply: horse and horse-2)."""
    taken = set()
    dirs = []
    for scan in scans:
        stem = pathlib.Path(os.fspath(scan)).stem or "scan"
        name, k = stem, 2
        while name in taken:
            name, k = f"{stem}-{k}", k + 1
        taken.add(name)
        dirs.append(os.path.join(os.fspath(out_dir), name))
    return dirs


def _run_one(scan: str, out_dir: str, options: Dict[str, Any]) -> Tuple[Any, ...]:
    """One pipeline run, in a worker: (report dict or None, error, error type, seconds). A
    module-level function, so that Dask and process pools can pickle it by name."""
    t0 = time.perf_counter()
    try:
        report = pipeline(scan, out_dir, **options).json
        return report, None, None, time.perf_counter() - t0
    except Exception as e:  # every failure is this scan's result, never the batch's
        return None, str(e), type(e).__name__, time.perf_counter() - t0


def run(
    scans: Sequence[PathLike],
    out_dir: PathLike,
    client: Any = None,
    *,
    max_workers: Optional[int] = None,
    progress: Optional[Callable[[ScanResult], Any]] = None,
    **pipeline_options: Any,
) -> List[ScanResult]:
    """Runs the pipeline on every scan, each into its own directory under `out_dir`, and
    returns a :class:`ScanResult` per scan in input order (a failure is a result, not an
    exception; unknown option names raise InvalidArgument at once).

    With a Dask ``distributed.Client`` each scan is one task (``pure=False``) on its workers:
    the scans and `out_dir` must be on a filesystem every worker sees, under the same paths,
    and layermesh must be installed on every worker. Without one the scans run in a local
    process pool of `max_workers` processes (default: as many as cores, at most one per scan;
    started with "spawn": a forked child would inherit the library's thread pools without
    their threads; so a script calling this must do it under ``if __name__ == "__main__":``).

    `pipeline_options` go to :func:`layermesh.pipeline` unchanged (faces, map_size, level,
    up, template, motion, threads, ...). Threads: the results do not depend on them. In the
    process pool, ``threads`` defaults to cores / processes (at least 1) so the pool does not
    oversubscribe the machine; on Dask it is the library's default (0 = every core of the
    worker's machine) unless given (docs/batch.md). `progress(result)` is called in this
    process as each scan finishes, in completion order."""
    scans = [os.fspath(s) for s in scans]
    _pipeline_options(dict(pipeline_options))  # unknown names fail here, not once per scan
    dirs = out_dirs(scans, out_dir)
    os.makedirs(os.fspath(out_dir), exist_ok=True)
    results: List[Optional[ScanResult]] = [None] * len(scans)
    start = time.perf_counter()

    def finish(i: int, outcome: Tuple[Any, ...]) -> None:
        results[i] = ScanResult(scans[i], dirs[i], *outcome)
        if progress is not None:
            progress(results[i])

    def failure(e: BaseException) -> Tuple[Any, ...]:
        return None, str(e) or repr(e), type(e).__name__, 0.0

    if scans and client is not None:
        from distributed import as_completed  # Dask only when a client is given

        futures = {client.submit(_run_one, s, d, pipeline_options, pure=False): i
                   for i, (s, d) in enumerate(zip(scans, dirs))}
        for future in as_completed(list(futures)):
            try:
                outcome = future.result()
            except Exception as e:  # the task itself failed (a killed worker, a cancellation)
                outcome = failure(e)
            finish(futures[future], outcome)
    elif scans:
        cores = os.cpu_count() or 1
        workers = max_workers or min(len(scans), cores)
        options = dict(pipeline_options)
        if "threads" not in options and "num_threads" not in options:
            options["threads"] = max(1, cores // workers)
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            futures = {pool.submit(_run_one, s, d, options): i for i, (s, d) in enumerate(zip(scans, dirs))}
            for future in concurrent.futures.as_completed(futures):
                try:
                    outcome = future.result()
                except Exception as e:  # a worker process died (BrokenProcessPool)
                    outcome = failure(e)
                finish(futures[future], outcome)

    done = [r for r in results if r is not None]
    _write_summary(done, out_dir, client, time.perf_counter() - start)
    return done


def _write_summary(results: List[ScanResult], out_dir: PathLike, client: Any, seconds: float) -> None:
    """out_dir/batch.json, with the keys `layermesh batch` writes."""
    failed = sum(not r.ok for r in results)
    summary = {
        "generator": f"layermesh.batch ({version()})",
        "out_dir": os.fspath(out_dir),
        "client": None if client is None else getattr(getattr(client, "scheduler", None), "address", str(client)),
        "scans": [{"scan": r.scan, "status": "ok" if r.ok else "failed", "stage": r.stage, "error": r.error,
                   "seconds": r.seconds, "out_dir": r.out_dir} for r in results],
        "ok": len(results) - failed,
        "failed": failed,
        "seconds": seconds,
    }
    path = os.path.join(os.fspath(out_dir), "batch.json")
    staged = os.path.join(os.fspath(out_dir), ".batch.json.partial")
    with open(staged, "w") as f:
        json.dump(summary, f, indent=2, sort_keys=True)
        f.write("\n")
    os.replace(staged, path)
