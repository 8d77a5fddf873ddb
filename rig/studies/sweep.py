"""`rig sweep`: many replays, one engine (Dask distributed), one row per run.

A sweep file (TOML) names the bench, the scenario(s), the overrides as a grid (every
combination) and/or a list of cases, the measures to compute on each run and the limits
each must meet:

    name = "smoke"
    bench = "../ARTICLE/bench.toml"                     # relative to the sweep file
    scenarios = ["../ARTICLE/scenarios/step_10deg.toml"]
    keep_logs = "failed"                               # all | failed | none
    set = ["scenario.duration_s=0.5"]                  # for every run
    measures = ["oscillation_envelope_bar", "fault_events", "final_state"]
    [grid]
    "controller.prefilter_break_hz" = [20.0, 50.0]
    [[cases]]
    name = "flat curve"
    set = ["controller.boost_curve=flat"]
    [limits]
    oscillation_envelope_bar = {max = 1.0}
    final_state = {equals = "running"}

A run is a pure function (bench, scenario, overrides) -> measures (+ its log). Runs go to
a Dask cluster: by default a local one of worker processes (dashboard off, bound to
127.0.0.1), or an existing one by its address. Each row is written to DIR/results.jsonl as
its run finishes (flushed and synced), so a sweep killed at any point resumes with
--resume and runs only what is missing; a worker that dies is replaced and its runs
retried; a run that fails is a failed row with its reason. At the end: results.json,
results.csv, junit.xml, and a heat map (two swept keys) or line plot (one) per measure.
"""
import os
import time
from pathlib import Path

from rig.errors import RigInputError
from rig.outputs import OutputFile
from rig.strict_json import clean, dumps
from rig.studies.measures import compute, meets_limit
from rig.studies.sweep_file import load_sweep
from rig.studies.sweep_results import (
    RESULTS,
    _limit_text,
    read_rows,
    sweep_identity,
    write_outputs,
)


def run_case(spec, log_dir):
    """One run: replay, measures, verdicts. Never raises: a failure is a row with a reason."""
    import tempfile

    from rig.config import RigSetup, parse_overrides
    from rig.logs.columns import open_log
    from rig.sim.replay import replay
    t0 = time.perf_counter()
    row = {"index": spec["index"], "id": spec["id"], "case": spec["case"],
           "scenario": Path(spec["scenario"]).stem, "grid": spec["grid"],
           "overrides": spec["overrides"], "measures": {}, "verdicts": {},
           "status": "passed", "reason": "", "log": None, "worker_pid": os.getpid()}
    log_path = Path(log_dir) / f"{spec['index']:04d}-{spec['id']}.mcap"
    try:
        setup = RigSetup(spec["bench"], spec["scenario"], parse_overrides(spec["overrides"]))
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run.mcap"
            result = replay(setup, out, sweep_mode=True)
            log = open_log(out)
            row["measures"] = compute(spec["measures"], log, result, setup)
            for name, lim in spec["limits"].items():
                row["verdicts"][name] = meets_limit(row["measures"].get(name), lim)
            if not all(row["verdicts"].values()):
                row["status"] = "failed"
                row["reason"] = "; ".join(f"{n} = {row['measures'].get(n)!r} outside "
                                          f"{_limit_text(spec['limits'][n])}"
                                          for n, ok in row["verdicts"].items() if not ok)
            keep = spec["keep_logs"] == "all" or (spec["keep_logs"] == "failed"
                                                   and row["status"] != "passed")
            if keep:
                with OutputFile(log_path, "sweep log") as o:
                    os.replace(out, o.temp)
                    o.commit()
                row["log"] = str(log_path)
    except RigInputError as exc:
        row["status"], row["reason"] = "error", str(exc)
    except Exception as exc:   # a run that breaks is a row, never a failed sweep
        row["status"], row["reason"] = "error", f"{type(exc).__name__}: {exc}"
    row["wall_s"] = time.perf_counter() - t0
    return clean(row)


def start_client(scheduler=None, workers=None):
    """A Dask client: to `scheduler` (tcp://HOST:PORT), else a local cluster of worker
    processes on 127.0.0.1 with no dashboard."""
    import logging

    from dask.distributed import Client, LocalCluster
    logging.getLogger("distributed").setLevel(logging.ERROR)
    from rig.kernels import numba_cache_dir
    os.environ.setdefault("NUMBA_CACHE_DIR", str(numba_cache_dir()))
    if scheduler:
        try:
            return Client(scheduler, timeout=30), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise RigInputError("--scheduler", f"cannot reach {scheduler}: {exc}") from None
    n = workers or min(os.cpu_count() or 1, 4)
    # everything on loopback: the scheduler's HTTP server (dashboard, health) too, which
    # would otherwise try 8787 on every interface. The workers' own log only at CRITICAL: a
    # run's failure comes back through its future (retried, then raised), and at a stop
    # (SIGTERM, Ctrl-C) a worker whose heartbeat meets the scheduler already closed logged
    # an ERROR with its traceback under the sweep's one-line refusal
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address="127.0.0.1:0", host="127.0.0.1",
                           worker_dashboard_address=None, silence_logs=logging.CRITICAL)
    return Client(cluster), cluster


def run_sweep(sweep_path, out_dir, *, scheduler=None, workers=None, resume=False,
              progress=True):
    """Run (or finish) a sweep; returns (sweep, plan, rows in plan order)."""
    from dask.distributed import as_completed
    sw, plan = load_sweep(sweep_path)
    out_dir = Path(out_dir)
    results = out_dir / RESULTS
    if out_dir.exists() and not out_dir.is_dir():
        raise RigInputError("--out", f"{out_dir} is not a folder")
    if results.exists() and not resume:
        raise RigInputError("--out", f"{results} exists: --resume finishes that sweep, or "
                                     f"choose another --out")
    done = read_rows(out_dir, plan, sw.measures) if resume else {}
    (out_dir / "logs").mkdir(parents=True, exist_ok=True)
    todo = [s for s in plan if s["id"] not in done]
    lock = OutputFile(out_dir / "sweep.lock", "--out").acquire()   # one sweep per folder
    try:
        sweep_identity(out_dir, sweep_path, resume)
        if todo:
            client, cluster = start_client(scheduler, workers)
            try:
                futures = [client.submit(run_case, s, str(out_dir / "logs"), key=f"run-{s['id']}",
                                         retries=3, pure=False) for s in todo]
                bar = None
                if progress:
                    from tqdm import tqdm
                    bar = tqdm(total=len(plan), initial=len(plan) - len(todo), unit="run",
                               desc=f"sweep {sw.name}")
                with results.open("a") as fh:
                    for fut in as_completed(futures):
                        row = fut.result()
                        fh.write(dumps(row) + "\n")
                        fh.flush()
                        os.fsync(fh.fileno())
                        done[row["id"]] = row
                        if bar is not None:
                            bar.update(1)
                if bar is not None:
                    bar.close()
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    finally:
        lock.release()
    rows = [done[s["id"]] for s in plan]
    write_outputs(sw, plan, rows, out_dir)
    return sw, plan, rows


def summarize_log(path):
    """One row of `rig inspect DIR`: what the summary says of one log, or its problem."""
    from rig.logs.inspect import load_for, summarize
    try:
        s = summarize(load_for(path))
    except RigInputError as exc:
        return {"file": str(path), "problem": exc.problem}
    final = s["state_transitions"][-1]["detail"] if s["state_transitions"] else ""
    return {"file": str(path), "finished": s["finished"], "duration_s": s["duration_s"],
            "messages": s["messages"], "faults": sum(s["fault_events"].values()),
            "final": final, "article": s["run"].get("article"), "damage": len(s["damage"])}


def inspect_folder(folder, scheduler=None, workers=None):
    """Summaries of every *.mcap in a folder, on the sweep's engine; the files of a split
    log (RUN-0000.mcap, RUN-0001.mcap, ...) are one run, summarised as RUN.mcap."""
    from rig.logs.writer_process import segment_of, segment_path
    paths = set()
    for p in Path(folder).glob("*.mcap"):
        seg = segment_of(p)
        run = seg[0] if seg is not None else None
        paths.add(str(run if run is not None and not run.exists()
                      and Path(segment_path(run, 0)).exists() else p))
    paths = sorted(paths)
    if not paths:
        raise RigInputError(folder, "no .mcap logs in this folder")
    client, cluster = start_client(scheduler, workers)
    try:
        return client.gather(client.map(summarize_log, paths, pure=False))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
