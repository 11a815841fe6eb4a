"""Running a study's cases on Dask (``dask.distributed``): the cluster, the submission, resume and progress.

With no client and no scheduler address a ``LocalCluster`` is started on this machine (worker processes, one
thread each, one per core by default, forked from this process on Linux: see :func:`start_method`); with an
address (``tcp://host:8786``) the cases go to a running ``dask scheduler``. Each case is one task,
:func:`auscultador.study.run.run_case`; its inputs (vehicle file and track definition texts) travel with the
task, and the worker writes its files under the study's output folder, which every worker must therefore reach
at the same path (this machine, or a shared file system). A track given as a built folder must be readable by
the workers at its path too.

Cases whose folder holds the completion marker (``done.json``) are not run again: a killed study resumes where
it stopped. A case that fails (in its steps, or because its worker died) is recorded with its error and the
others go on; it is run again by the next invocation. The summary is rewritten from the rows as cases finish
(at most every :data:`FLUSH_EVERY` s, and at the end): the markers are the record, the summary their table.

:func:`run_cases` does all of that for any list of cases: a study's (:func:`run_study`) or a campaign's recorded
logs (:mod:`auscultador.study.campaign`), whose marker also records the digest of the log's inputs.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from .cases import resolve_cases
from .run import DONE, FAILED, case_dir, run_case
from .spec import StudySpec
from .summary import summary_frame, write_summary

#: Least time between two rewrites of the summary while cases finish, s.
FLUSH_EVERY = 15.0


def completed_rows(cases: list[dict], out: Path, retry_failed: bool = False) -> dict[str, dict]:
    """The rows of the cases already complete in ``out`` (their marker read), by id.

    A case is complete when its folder holds ``done.json``, or ``failed.json`` (its own steps failed: the
    same inputs and seeds fail again) unless ``retry_failed``. A case whose worker died has no marker.
    """
    rows = {}
    for c in cases:
        for marker, status in ((DONE, "done"), (FAILED, "failed")):
            if status == "failed" and retry_failed:
                continue
            try:
                row = json.loads((case_dir(out, c["id"]) / marker).read_text())
            except (OSError, ValueError):
                continue
            # a campaign's log is named by the user: its marker counts only for the inputs it was made from
            if row.get("case") == c["id"] and row.get("status") == status \
                    and row.get("inputs_sha256") == c.get("inputs_sha256"):
                rows[c["id"]] = row
                break
    return rows


class Progress:
    """Live count of cases done / failed / running and an ETA, on a stream (off a tty: a line per change, and
    every 30 s)."""

    def __init__(self, total: int, skipped: int, stream=None, enabled: bool = True):
        self.total, self.skipped = total, skipped
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.t0 = time.perf_counter()
        self.last = None
        self.printed = self.t0

    def message(self, text: str) -> None:
        if self.enabled:
            print(text, file=self.stream, flush=True)

    def update(self, done: int, failed: int, running: int, final: bool = False) -> None:
        if not self.enabled:
            return
        todo = self.total - self.skipped
        finished = done + failed
        elapsed = time.perf_counter() - self.t0
        eta = "" if not finished or finished == todo else f", ETA {elapsed / finished * (todo - finished):.0f} s"
        line = (f"cases: {self.skipped + done}/{self.total} complete ({self.skipped} from before), {failed} failed, "
                f"{running} running, {todo - finished - running} waiting, {elapsed:.0f} s{eta}")
        state = (done, failed, running)
        if self.tty:
            self.stream.write("\r" + line.ljust(100) + ("\n" if final else ""))
            self.stream.flush()
        elif state != self.last or final or time.perf_counter() - self.printed > 30:
            print(line, file=self.stream, flush=True)
            self.printed = time.perf_counter()
        self.last = state


def _dashboard(client) -> str | None:
    try:
        port = client.scheduler_info().get("services", {}).get("dashboard")
    except Exception:  # noqa: BLE001 - the address is a courtesy
        return None
    return client.dashboard_link if port else None


def start_method() -> str:
    """How the ``LocalCluster`` started here makes its worker processes: ``"fork"`` on Linux, else ``"spawn"``.

    A forked worker starts with this process's imports (``auscultador``, CasADi, NumPy: about 1 s of CPU per
    worker when spawned) and its per-process model cache, and needs no ``if __name__ == "__main__"`` guard in
    the calling script; Dask's default, ``spawn``, starts a fresh interpreter. macOS keeps ``spawn``
    (forking a process that has used its system frameworks is unsafe there). Only the start of the
    ``LocalCluster`` made by :func:`start_client` is concerned: a client or a scheduler of yours keeps its own.
    """
    import multiprocessing

    return "fork" if sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods() \
        else "spawn"


def _local_config():
    """The Dask configuration of the ``LocalCluster`` made here (a context manager)."""
    import dask
    import distributed  # noqa: F401 - its defaults first: leaving the context would otherwise drop them all

    # The workers' statistical profiler samples every thread's stack each 10 ms and the system monitor polls
    # psutil twice a second, on the cores the cases need (12 cases of 20 s: 0.86 -> 0.80-0.83 x sequential,
    # within the machine's noise); the study's own timings are in its summary
    return dask.config.set({"distributed.worker.multiprocessing-method": start_method(),
                            "distributed.worker.profile.enabled": False,
                            "distributed.admin.system-monitor.interval": "2s",
                            "distributed.admin.system-monitor.gil.enabled": False})


def start_client(scheduler: str | None = None, workers: int | None = None):
    """A Dask client: on ``scheduler`` (an address), else on a new ``LocalCluster`` of ``workers`` processes.

    The worker processes of the ``LocalCluster`` are started as :func:`start_method` says (forked on Linux).
    Returns ``(client, cluster)``; ``cluster`` is ``None`` for an external scheduler. Close both when done.
    """
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="20s"), None
    n = workers or os.cpu_count() or 1
    dashboard = ":0"       # a free port: other clusters may run on this machine
    with _local_config():
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=dashboard,
                               silence_logs=logging.CRITICAL)
    return Client(cluster), cluster


def run_study(spec: StudySpec, out: str | Path, client=None, scheduler: str | None = None,
              workers: int | None = None, progress: bool = True, retry_failed: bool = False,
              on_row: Callable[[dict], None] | None = None):
    """Run every case of ``spec`` not yet complete in ``out``; returns the summary DataFrame.

    Parameters
    ----------
    spec
        The study.
    out
        Output folder (``summary.csv``, ``summary.parquet``, ``cases/<id>/``), created if needed.
    client
        A ``distributed.Client`` to use; if ``None``, one is made (see :func:`start_client`) when there is
        anything to run, and closed at the end.
    scheduler, workers
        For the client made here.
    progress
        Print the live counts (and the dashboard address) on stderr.
    retry_failed
        Run again the cases that failed in their own steps last time (by default they are complete: their
        inputs and seeds are the same, so is their failure).
    on_row
        Called with each new summary row as its case finishes.
    """
    return run_cases(resolve_cases(spec), list(spec.axes), f"study '{spec.name}'", out, client=client,
                     scheduler=scheduler, workers=workers, progress=progress, retry_failed=retry_failed,
                     on_row=on_row)


def run_cases(cases: list[dict], axes: list[str], label: str, out: str | Path, client=None,
              scheduler: str | None = None, workers: int | None = None, progress: bool = True,
              retry_failed: bool = False, on_row: Callable[[dict], None] | None = None):
    """Run every case not yet complete in ``out`` (a study's, or a campaign's logs); returns the summary.

    Parameters
    ----------
    cases
        The resolved cases (:func:`~auscultador.study.cases.resolve_cases`,
        :func:`~auscultador.study.campaign.resolve_logs`).
    axes
        The summary's axis columns.
    label
        What runs, for the progress lines (``"study 'x'"``).
    out, client, scheduler, workers, progress, retry_failed, on_row
        As :func:`run_study`.
    """
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    rows = completed_rows(cases, out, retry_failed)
    todo = [c for c in cases if c["id"] not in rows]
    prog = Progress(len(cases), len(rows), enabled=progress)
    failed_before = sum(1 for r in rows.values() if r["status"] != "done")

    def flush():
        df = summary_frame(list(rows.values()), axes, cases)
        write_summary(df, out, axes)
        return df

    if not todo:
        prog.message(f"all {len(cases)} cases already complete in {out}"
                     + (f" ({failed_before} failed; --retry-failed runs them again)" if failed_before else ""))
        return flush()
    own = client is None
    with contextlib.ExitStack() as stack:
        if own:
            if not scheduler:
                # for the whole run: a worker the nanny restarts (a case crashed it) is started the same way
                stack.enter_context(_local_config())
            client, cluster = start_client(scheduler, workers)
            stack.callback(_close, client, cluster)
        link = _dashboard(client)
        nworkers = len(client.scheduler_info().get("workers", {}))
        prog.message(f"{label}: {len(todo)} of {len(cases)} cases to run on {nworkers} Dask workers"
                     + (f"; dashboard {link}" if link else ""))
        futures = {client.submit(run_case, c, str(out), key=f"case-{c['id']}-{time.time_ns()}", pure=False): c
                   for c in todo}
        # The summary's libraries (pandas, pyarrow: ~0.4 s of CPU) are imported while the first cases run, not
        # after the last one, where they would add to the study's wall time.
        threading.Thread(target=_import_summary_libraries, name="auscultador-summary-imports", daemon=True).start()
        df = _collect(client, futures, rows, out, prog, flush, on_row)
    return df if df is not None else summary_frame(list(rows.values()), axes, cases)


def _import_summary_libraries() -> None:
    try:
        import pandas  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:        # write_summary says so itself, at the end
        pass


def _close(client, cluster) -> None:
    client.close()
    if cluster is not None:
        cluster.close()


def _collect(client, futures: dict, rows: dict, out: Path, prog: Progress, flush, on_row):
    """Gather the cases' rows as they finish; returns the summary table of the last flush (every row)."""
    from distributed import wait

    df = None
    pending = set(futures)
    done = failed = 0
    flushed = time.perf_counter()
    keys = {f.key for f in futures}
    try:
        threads = dict(client.nthreads())
    except Exception:  # noqa: BLE001
        threads = {}
    while pending:
        try:
            finished, pending = wait(pending, timeout=1.0, return_when="FIRST_COMPLETED")
        except TimeoutError:
            finished = set()
        for fut in finished:
            case = futures[fut]
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - the worker died or the task could not run
                # no marker: the next invocation runs it again
                row = {"case": case["id"], "status": "failed", "error": f"{type(exc).__name__}: {exc}",
                       "wall_s": None}
            rows[case["id"]] = row
            if row["status"] == "done":
                done += 1
            else:
                failed += 1
            if on_row is not None:
                on_row(row)
        # The summary is rewritten at most every FLUSH_EVERY s and at the end (a rewrite costs the parent tens of
        # ms while the workers need the cores); each case's marker is already on disk, so a killed batch loses
        # nothing: the next invocation rebuilds the summary from the markers.
        if finished and (not pending or time.perf_counter() - flushed >= FLUSH_EVERY):
            df = flush()
            flushed = time.perf_counter()
        try:
            # "processing" counts the tasks sent to a worker, queued ones too: at most a task per thread runs
            running = sum(min(sum(1 for k in ks if k in keys), threads.get(w, 1))
                          for w, ks in client.processing().items())
        except Exception:  # noqa: BLE001 - the count is a courtesy
            running = 0
        prog.update(done, failed, min(running, len(pending)), final=not pending)
    return df
