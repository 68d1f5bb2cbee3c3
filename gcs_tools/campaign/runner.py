"""`tri-gcs campaign run`: every case of a campaign on a local process pool (default) or a Ray cluster.

Cases are independent and seeded from the campaign, so any backend and any order give the same rows.
Each finished row goes to the journal at once; a campaign started again on the same directory skips
what is done. A case's own error or time-out is its row; a worker that dies under a case is found by
flying the cases it held again one at a time, and the one that kills its worker alone is recorded
as crashed. Ctrl-C stops the workers and keeps every finished row.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from dataclasses import asdict, replace
from collections import Counter, deque
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Callable

from .equivalence import run_equivalence
from .plan import Campaign, Case
from .results import (EQUIVALENCE_JOURNAL, EQUIVALENCE_TABLE, JOURNAL, META, TABLE, Journal, clean, failed_row, inputs,
                      run_case, write_table)

BACKENDS = ("local", "ray")
TABLE_EVERY_S = 30.0  # results.parquet is rewritten from the journal this often while cases finish


class CampaignRunError(ValueError):
    """A campaign that cannot start: the directory holds another one, an unknown backend, no Ray."""


def _worker_signals() -> None:
    """Workers leave Ctrl-C to the driver, which stops them with SIGTERM, whose default (not the CLI's
    handler, inherited by fork) ends them at once: a case is never recorded as interrupted."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    for handle in _LOCKS.values():  # the directory's lock is the driver's alone: a worker left behind by a
        handle.close()  # killed driver must not keep a resume out


_LOCKS: dict = {}  # directory -> the open lock file, held while this process runs its campaign


def _lock(out_dir: Path) -> None:
    """One runner per directory: a second `campaign run` on it is refused while the first runs."""
    import fcntl

    key = str(out_dir.resolve())
    if key in _LOCKS:
        return
    handle = open(out_dir / ".lock", "w")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        raise CampaignRunError(f"{out_dir} is in use by another `tri-gcs campaign run`; wait for it or stop it") from None
    _LOCKS[key] = handle


def _unlock(out_dir: Path) -> None:
    handle = _LOCKS.pop(str(out_dir.resolve()), None)
    if handle is not None:
        handle.close()


def open_directory(campaign: Campaign, out_dir: Path, restart: bool = False) -> Journal:
    """The campaign's directory: new, or the same campaign's to resume; another campaign's is refused."""
    out_dir.mkdir(parents=True, exist_ok=True)
    _lock(out_dir)
    try:
        return _prepare(campaign, out_dir, restart)
    except BaseException:
        _unlock(out_dir)
        raise


def _prepare(campaign: Campaign, out_dir: Path, restart: bool) -> Journal:
    meta_path = out_dir / META
    meta = {"name": campaign.name, "file": str(campaign.path), "digest": campaign.digest, "cases": len(campaign.cases),
            "seed": campaign.seed, "description": campaign.description, "axes": campaign.axes,
            "heatmap": list(campaign.heatmap) if campaign.heatmap else None, "drawn_axes": campaign.drawn_axes,
            "success": asdict(campaign.success)}
    if meta_path.is_file() and not restart:
        old = json.loads(meta_path.read_text())
        if old.get("digest") != campaign.digest:
            raise CampaignRunError(f"{out_dir} holds another campaign ({old.get('name')}, {old.get('cases')} cases, "
                                   f"from {old.get('file')}): give a new --out, or --restart to start it over")
    elif restart:
        for name in (JOURNAL, TABLE, META, EQUIVALENCE_JOURNAL, EQUIVALENCE_TABLE):
            (out_dir / name).unlink(missing_ok=True)
    meta_path.write_text(json.dumps(meta, indent=1))
    return Journal(out_dir / JOURNAL)


def run_campaign(campaign: Campaign, out_dir: str | Path, workers: int | None = None, backend: str = "local",
                 address: str | None = None, restart: bool = False, log=print, progress: bool | None = None,
                 case_runner: Callable = run_case, equivalence: float | None = None, report: bool = True) -> dict:
    """Fly the cases not yet in DIR's journal and write results.parquet; then re-fly the equivalence sample
    over UDP (`equivalence` overrides the file's fraction) and write the report. Returns counts and timing."""
    if backend not in BACKENDS:
        raise CampaignRunError(f"backend must be one of {', '.join(BACKENDS)}, got '{backend}'")
    out_dir = Path(out_dir)
    journal = open_directory(campaign, out_dir, restart)
    try:
        return _run_locked(campaign, out_dir, journal, workers, backend, address, log, progress, case_runner,
                           equivalence, report)
    finally:
        _unlock(out_dir)  # held until the equivalence sample and the report are written too


def _run_locked(campaign: Campaign, out_dir: Path, journal: Journal, workers, backend, address, log, progress,
                case_runner, equivalence, report) -> dict:
    pending = [c for c in campaign.cases if c.index not in journal.rows]
    workers = max(1, workers or os.cpu_count() or 1)
    done_before = len(journal.rows)
    log(f"[{campaign.name}] {len(campaign.cases)} cases, {done_before} already done, {len(pending)} to fly "
        f"({backend}{'' if backend == 'ray' else f', {workers} workers'}) -> {out_dir}")
    bar = _progress(len(campaign.cases), done_before, progress)

    last_table = [time.monotonic()]

    def record(case: Case, row: dict) -> None:
        journal.append(clean({**inputs(case), **row}))
        bar(row)
        if time.monotonic() - last_table[0] > TABLE_EVERY_S:  # a report can be built while it runs
            last_table[0] = time.monotonic()
            try:
                write_table(journal.sorted_rows(), out_dir / TABLE)
            except OSError:  # the journal is the record; the table is written again at the end
                pass

    started = time.perf_counter()
    interrupted = False
    try:
        if backend == "ray":
            _run_ray(pending, campaign, workers, address, record, case_runner)
        else:
            _run_local(pending, campaign, workers, record, case_runner)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        journal.close()
        bar.close()
    wall = time.perf_counter() - started
    rows = Journal(out_dir / JOURNAL).sorted_rows()  # the file is the truth (a Ctrl-C may land mid-append)
    if rows:
        write_table(rows, out_dir / TABLE)
    flown = len(rows) - done_before
    summary = {"cases": len(campaign.cases), "done": len(rows), "flown_now": flown, "wall_s": round(wall, 2),
               "interrupted": interrupted, "statuses": dict(Counter(r.get("status") for r in rows)),
               "survived": sum(bool(r.get("survived")) for r in rows)}
    if interrupted:
        log(f"[{campaign.name}] stopped: {len(rows)} of {len(campaign.cases)} cases done and kept in {out_dir / JOURNAL};"
            " run the same command again to go on")
    else:
        log(f"[{campaign.name}] {flown} cases in {wall:.1f} s; {summary['survived']} of {len(rows)} survived; "
            f"statuses {summary['statuses']}")
        if equivalence is not None:
            campaign = replace(campaign, equivalence=equivalence)
        sample = [campaign.cases[i] for i in campaign.equivalence_sample()]
        try:
            summary["equivalence_cases"] = len(run_equivalence(sample, out_dir, campaign.success,
                                                               lambda text: log(f"[{campaign.name}] {text}")))
        except KeyboardInterrupt:
            summary["interrupted"] = True
            log(f"[{campaign.name}] stopped in the equivalence sample; run the same command again to go on")
    if report and rows:
        from .report import build_campaign_report

        build_campaign_report(out_dir)
        log(f"[{campaign.name}] report: {out_dir / 'report.md'}")
    return summary


def _progress(total: int, initial: int, enabled: bool | None):
    """A tqdm bar with ETA on a terminal; silent when stderr is not one or CI is set."""
    if enabled is None:
        enabled = sys.stderr.isatty() and not os.environ.get("CI")

    class Bar:
        def __init__(self):
            self.bar = None
            if enabled:
                from tqdm import tqdm

                self.bar = tqdm(total=total, initial=initial, unit="case", dynamic_ncols=True)
            self.failed = 0

        def __call__(self, row: dict) -> None:
            self.failed += not row.get("survived")
            if self.bar is not None:
                self.bar.set_postfix(lost=self.failed, refresh=False)
                self.bar.update(1)

        def close(self) -> None:
            if self.bar is not None:
                self.bar.close()

    return Bar()


def _run_local(pending: list[Case], campaign: Campaign, workers: int, record, case_runner) -> None:
    queue = deque(pending)
    while queue:
        suspects = _pool_pass(queue, campaign, workers, record, case_runner)
        for case in suspects:  # the pool broke under these: each alone finds the one that breaks it
            rows = {}
            _pool_pass(deque([case]), campaign, 1, lambda c, r: rows.__setitem__(c.index, r), case_runner)
            record(case, rows.get(case.index) or failed_row(
                "crashed", "the worker process died while flying this case, also when flown alone"))


def _pool_pass(queue: deque, campaign: Campaign, workers: int, record, case_runner) -> list[Case]:
    """Fly cases from the queue until it is empty or the pool breaks; returns the cases in flight when it
    broke (left without a row; those not yet submitted stay in the queue)."""
    args = (campaign.case_timeout_s, campaign.success)
    suspects: list[Case] = []
    broken = False
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_signals)
    inflight: dict = {}
    try:
        while (queue or inflight) and not broken:
            while queue and len(inflight) < 2 * workers:
                case = queue.popleft()
                try:
                    inflight[pool.submit(case_runner, case, *args)] = case
                except BrokenProcessPool:  # a worker died before its future said so: this case never ran
                    queue.appendleft(case)
                    broken = True
                    break
            if broken:
                break
            done, _ = wait(inflight, return_when=FIRST_COMPLETED)
            for future in done:
                case = inflight.pop(future)
                try:
                    row = future.result()
                except BrokenProcessPool:
                    suspects.append(case)
                    broken = True
                    continue
                except Exception as exc:  # a runner that raised (run_case itself turns errors into rows)
                    row = failed_row("error", f"{type(exc).__name__}: {exc}")
                record(case, row)
    except KeyboardInterrupt:
        _terminate(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return suspects + list(inflight.values())


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop the workers now (a case takes seconds; Ctrl-C should not wait for them)."""
    for process in list(getattr(pool, "_processes", {}).values()):
        process.terminate()


def _run_ray(pending: list[Case], campaign: Campaign, workers: int, address: str | None, record, case_runner) -> None:
    try:
        import ray
    except ImportError:
        raise CampaignRunError("the ray backend needs Ray: pip install 'tri-ftc[cluster]'") from None
    started_here = not ray.is_initialized()
    if started_here:  # an address joins a cluster; none starts a local one with `workers` CPUs
        ray.init(address=address, num_cpus=None if address else workers, include_dashboard=False,
                 log_to_driver=False, configure_logging=False)
    remote = ray.remote(num_cpus=1, max_retries=0)(case_runner)
    cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
    queue, inflight = deque(pending), {}
    try:
        while queue or inflight:
            while queue and len(inflight) < 2 * cpus:
                case = queue.popleft()
                inflight[remote.remote(case, campaign.case_timeout_s, campaign.success)] = case
            ready, _ = ray.wait(list(inflight), num_returns=1)
            for ref in ready:
                case = inflight.pop(ref)
                try:
                    row = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:  # the runner raised (as the local pool's "error")
                    row = failed_row("error", str(exc).splitlines()[0])
                except ray.exceptions.RayError as exc:  # the worker died under it
                    row = failed_row("crashed", f"{type(exc).__name__}: {str(exc).splitlines()[0]}")
                record(case, row)
    except KeyboardInterrupt:
        for ref in inflight:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started_here:
            ray.shutdown()
