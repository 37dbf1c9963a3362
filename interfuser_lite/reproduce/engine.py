"""The jobs and the engine: Dask (`dask.distributed`), an embedded local cluster of single-threaded
processes by default, or a running scheduler; every job writes its own result into the cache."""
from __future__ import annotations

import contextlib
import hashlib
import logging
import sys
import time
from pathlib import Path

from tqdm.auto import tqdm

from interfuser_lite.reproduce.plan import (
    REPO,
    CostModel,
    Plan,
    _hours,
    _write_json,
    job_key,
    train_dir,
    trained_checkpoint,
)


# ----------------------------------------------------------------------------- jobs (run on workers)
def weights_sha256(checkpoint: Path) -> str:
    """sha256 (16 hex digits) of a checkpoint's weights alone, name by name: its file also holds the
    validation metrics and their wall time, which differ between two runs that train the same weights."""
    from interfuser_lite.model import read_checkpoint

    h = hashlib.sha256()
    for name, tensor in sorted(read_checkpoint(checkpoint)["model"].items()):
        h.update(name.encode() + b"\0" + tensor.contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def run_train_job(spec: dict, cache: str) -> dict:
    """Train one variant; returns {"steps", "best": validation metrics, "init": what it took from the
    starting checkpoint (training.fine_tune.PartialInit.summary) or None from scratch,
    "weights_sha256": its model's (weights_sha256), "wall_s"}. Its model is `trained_checkpoint(cache, spec)`."""
    import torch

    from interfuser_lite.model import InterFuserLite
    from interfuser_lite.training.config import TrainConfig, model_config_for
    from interfuser_lite.training.fine_tune import init_partial
    from interfuser_lite.training.trainer import train

    torch.set_num_threads(int(spec["train"].get("threads") or 1))
    out = train_dir(cache, spec)
    out.mkdir(parents=True, exist_ok=True)
    # A job killed before its first checkpoint left a run folder without last.pt: --force sets it aside
    # (train never replaces a run silently) and the job starts again.
    resume = (out / "run" / "last.pt").exists()
    start = str(REPO / spec["init"]["checkpoint"]) if spec["init"] else None
    cfg = TrainConfig(**spec["train"], data=str(REPO / spec["train_root"]), val=str(REPO / spec["val_root"]),
                      out=str(out / "run"), model_overrides=spec["overrides"], init_partial=start,
                      resume=resume, force=not resume)
    t0 = time.perf_counter()
    with open(out / "worker.log", "a") as log, contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
        result = train(cfg)   # its log lines and bars in the job's folder, not interleaved on the console
    # what the start took from the checkpoint, for the tables: a function of the two configs, so a
    # resumed job (which loaded last.pt instead) reports it as well
    init = init_partial(InterFuserLite(model_config_for(cfg)), start).summary() if start else None
    summary = {"steps": result["steps"], "best": result["best"], "init": init,
               "weights_sha256": weights_sha256(trained_checkpoint(cache, spec)),
               "wall_s": round(time.perf_counter() - t0, 1)}
    _write_json(out / "job.json", {"spec": spec, "result": summary})
    return summary


def run_eval_job(spec: dict, cache: str, trained: dict | None = None) -> dict:
    """Drive one route on one seed; returns the route's metrics (world.metrics), where its time went
    (`time_budget`: every row of the tables can say why it scores what it does) and the wall time.
    `trained`, the train job's result, makes Dask wait for it; the model is in the cache."""
    from interfuser_lite.driving.config import DrivingConfig
    from interfuser_lite.evaluate import run_one

    options = {k: v for k, v in spec["agent_options"].items() if k != "checkpoint_sha256"}
    if spec["trained"] is not None:
        options["checkpoint"] = str(trained_checkpoint(cache, spec["trained"]))
    elif options["checkpoint"] is not None:
        options["checkpoint"] = str(REPO / options["checkpoint"])
    t0 = time.perf_counter()
    metrics = run_one(spec["agent"], DrivingConfig.from_options(options), spec["town"], spec["route"], spec["seed"],
                      spec["weather"], max_steps=spec["max_steps"], time_budget=True)
    result = dict(metrics, wall_s=round(time.perf_counter() - t0, 1))
    _write_json(Path(cache) / "eval" / f"{job_key(spec)}.json", {"spec": spec, "result": result})
    return result


# ----------------------------------------------------------------------------- the engine
DASHBOARD = "127.0.0.1:0"   # this machine only, any free port


def open_client(scheduler: str | None, workers: int, dashboard: str = DASHBOARD):
    """A Dask client: of the cluster at `scheduler`, or of an embedded local cluster of
    `workers` single-threaded processes (nothing to start by hand), its scheduler and workers on
    127.0.0.1. Its status page (no login: it shows the workers, their logs and metrics) listens on
    `dashboard`, by default 127.0.0.1 on any free port: the scheduler always serves HTTP (None still
    asks for 8787, which a second run on the machine then finds taken), and Dask's ":0" would listen
    on every interface. Name an address (e.g. 0.0.0.0:8787) to watch it from another machine."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler)
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=dashboard, silence_logs=logging.ERROR)
    return Client(cluster)


def run_plan(plan: Plan, client, workers: int, progress: bool = True) -> None:
    """Submit every job without a cached result (train jobs first) and wait for all of them."""
    from dask.distributed import as_completed

    cache = str(plan.cache)
    cost = CostModel(plan.recipe)
    jobs = plan.jobs()
    pending = [j for j in jobs if j.result is None]
    for job in pending:
        if job.kind == "train":
            job.future = client.submit(run_train_job, job.spec, cache, key=f"train-{job_key(job.spec)}",
                                       priority=10, pure=False)
    for job in pending:
        if job.kind == "eval":
            trained = plan.trains[job.needs] if job.needs else None
            dep = None if trained is None else (trained.future if trained.result is None else trained.result)
            job.future = client.submit(run_eval_job, job.spec, cache, dep, key=f"eval-{job_key(job.spec)}",
                                       priority=1 if job.needs else 5, pure=False)
    by_future = {j.future.key: j for j in pending}
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(pending), desc="reproduce", unit="job", disable=not progress)
    bar.set_postfix_str(f"left ~{_hours(cost.remaining_s(jobs, workers))}")
    try:
        for future in as_completed([j.future for j in pending]):
            job = by_future[future.key]
            job.result = future.result()   # a failed job raises here, with the worker's traceback
            job.commit()
            if job.previous and job.previous.get("weights_sha256") != job.result["weights_sha256"]:
                tqdm.write(f"reproduce: {job.spec['variant']} trained again (its checkpoint is not committed) "
                           "gives other weights than the run that made its committed drives: delete them "
                           f"from {plan.committed} for results from one model", file=sys.stderr)
            cost.observe(job, float(job.result.get("wall_s", 0.0)))
            bar.update(1)
            bar.set_postfix_str(f"left ~{_hours(cost.remaining_s(jobs, workers))}")
    finally:
        bar.close()
