"""The whole pipeline as one Prefect flow: every stage of dvc.yaml, in dependency order, as a task.

    python -m flows.pipeline [--params params.yaml] [--dvc dvc.yaml] [--from perturb] [--to cot]
        [--only STAGE ...] [--runner threads|dask] [--dask-address tcp://host:8786] [--workers 2]

What each task runs is the stage's own entry point, `stages.<name>.main`, with exactly the
arguments of its dvc.yaml `cmd` (so the flow and `dvc repro` cannot drift apart; a stage added to
dvc.yaml joins the flow by itself). The three data stages that fan out run shard by shard
instead, through the same library shard functions their own flows use (flows.semantic,
flows.curation, flows.cot), and their outputs equal the stage's:

  semantic_filter  flows.semantic.judge_shard_task x flows.semantic_shards, then merge_task
  perturb          flows.curation.plan_task, perturb_shard_task per shard (params perturb.shard_size), merge_task
  cot              flows.cot.cot_shard_task x flows.cot_shards, then cot_merge_task

Shards are `.submit`ted to the flow's task runner: Prefect's ThreadPoolTaskRunner (`threads`) or
prefect-dask's DaskTaskRunner (`dask`: a running scheduler at params flows.dask_address, or a
LocalCluster of flows.dask_workers processes started for the run). Stage tasks run in the flow's
process, one after the other.

Retries: the tasks that call remote models (semantic filter shards, CoT shards, and the stages
that may refine with a VLM server: evaluate, refine) retry `flows.remote_retries` times with
`flows.remote_retry_delays_s`, but only on transient errors (server unreachable, timeouts,
429 / 5xx after the client's own retries; see `is_transient`): a deterministic error fails at
once. Local stages retry `flows.stage_retries` times (default 0).

Caching: DVC owns cross-run caching (dvc.lock); this flow always runs the stages it is asked to
(shards that finished in an earlier run are still skipped by their own manifests / answer
caches). The only Prefect cache is per run (`INPUTS + TASK_SOURCE + RUN_ID`): with
`flows.flow_retries` > 0, a retried flow run takes the stages it already completed from the cache
and resumes at the one that failed. That cache's results live in Prefect's local result storage
(PREFECT_HOME/storage).

Exit status 0 when every selected stage completed, 1 otherwise. Environment: flows/_prefect_env.py
(PREFECT_HOME under runs/, analytics off, WARNING logs); without PREFECT_API_URL the process starts
a temporary Prefect server (~6-8 s).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import inspect
import os
import shlex
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import yaml

import flows  # noqa: F401  (sets the Prefect environment before prefect is imported)

# isort: split
from prefect import flow, task
from prefect.cache_policies import INPUTS, RUN_ID, TASK_SOURCE

from flows.runners import make_task_runner
from refineany3d.config import FlowsConfig, Params

REMOTE_STAGES = (
    "semantic_filter",
    "semantic_filter_real",
    "cot",
    "cot_real",
    "evaluate_refine3d",
    "evaluate_closed_set",
    "evaluate_autolabel",
    "evaluate_convergence",
    "refine",
)
FAN_OUT_STAGES = ("semantic_filter", "perturb", "cot")
TRANSIENT_NAMES = {
    "JudgeUnavailable",
    "BackendUnavailable",
    "VLLMUnavailable",
    "CaptionUnavailable",
    "TransportError",
    "TimeoutException",
    "ConnectError",
    "ReadTimeout",
    "RemoteProtocolError",
}
UNAVAILABLE_RC = 3  # a stage's exit status for "the remote model could not be reached" (stages.semantic_filter)
_ARGV_LOCK = threading.Lock()


class StageFailed(RuntimeError):
    """A stage's entry point exited non-zero."""

    def __init__(self, stage: str, rc: int | str | None) -> None:
        super().__init__(f"stage {stage!r} exited with status {rc}")
        self.stage, self.rc = stage, rc


# ---------------------------------------------------------------- dvc.yaml -> ordered stages


@dataclass(frozen=True)
class Stage:
    """One dvc.yaml stage: its module, its arguments, what it reads and writes."""

    name: str
    module: str
    argv: tuple[str, ...]
    deps: tuple[str, ...] = ()
    outs: tuple[str, ...] = ()

    def arg(self, flag: str, default: str | None = None) -> str | None:
        """The value after `--flag` in the stage's arguments."""
        argv = list(self.argv)
        return argv[argv.index(flag) + 1] if flag in argv[:-1] else default


def _paths(entries: list) -> tuple[str, ...]:
    out = []
    for e in entries or []:
        out += list(e) if isinstance(e, dict) else [e]
    return tuple(str(p) for p in out)


def parse_stage(name: str, spec: dict) -> Stage:
    """A dvc.yaml stage whose cmd is `python -m <module> ARGS`."""
    cmd = shlex.split(spec["cmd"]) if isinstance(spec["cmd"], str) else list(spec["cmd"])
    if len(cmd) < 3 or cmd[1] != "-m":
        raise ValueError(f"dvc.yaml stage {name!r}: cmd must be `python -m <module> ...`, got {spec['cmd']!r}")
    outs = _paths(spec.get("outs")) + _paths(spec.get("metrics")) + _paths(spec.get("plots"))
    return Stage(name, cmd[2], tuple(cmd[3:]), _paths(spec.get("deps")), outs)


def _inside(a: str, b: str) -> bool:
    a, b = os.path.normpath(a), os.path.normpath(b)
    return a == b or a.startswith(b + os.sep) or b.startswith(a + os.sep)


def order_stages(stages: list[Stage]) -> list[Stage]:
    """Topological order (a stage after every stage whose outputs it reads), ties in file order."""
    needs = {
        s.name: {o.name for o in stages if o is not s and any(_inside(d, p) for d in s.deps for p in o.outs)}
        for s in stages
    }
    done: list[Stage] = []
    while len(done) < len(stages):
        ready = [s for s in stages if s not in done and needs[s.name] <= {d.name for d in done}]
        if not ready:
            cycle = sorted(n for n in needs if n not in {d.name for d in done})
            raise ValueError(f"dvc.yaml: the stages {cycle} depend on each other in a cycle")
        done.append(ready[0])
    return done


def read_stages(dvc_yaml: str | Path = "dvc.yaml") -> list[Stage]:
    spec = yaml.safe_load(Path(dvc_yaml).read_text())
    return order_stages([parse_stage(n, s) for n, s in (spec.get("stages") or {}).items()])


def select(
    stages: list[Stage], only: list[str] | None = None, start: str | None = None, stop: str | None = None
) -> list[Stage]:
    """The stages to run: `only` (in pipeline order), else the range start..stop (inclusive)."""
    names = [s.name for s in stages]
    for n in (only or []) + [x for x in (start, stop) if x]:
        if n not in names:
            raise ValueError(f"unknown stage {n!r}; dvc.yaml has {names}")
    if only:
        return [s for s in stages if s.name in only]
    lo = names.index(start) if start else 0
    hi = names.index(stop) if stop else len(names) - 1
    return stages[lo : hi + 1]


def with_params(stage: Stage, params_path: str) -> Stage:
    """The stage with its `--params` argument pointing at params_path."""
    argv = list(stage.argv)
    if "--params" in argv[:-1]:
        argv[argv.index("--params") + 1] = params_path
    return Stage(stage.name, stage.module, tuple(argv), stage.deps, stage.outs)


# ---------------------------------------------------------------- retry policy


def _chain(exc: BaseException | None) -> Iterator[BaseException]:
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        yield exc
        exc = exc.__cause__ or exc.__context__


def is_transient(exc: BaseException | None) -> bool:
    """A remote model that may answer later: unreachable, timed out, overloaded (429 / 5xx)."""
    for e in _chain(exc):
        if isinstance(e, StageFailed) and e.rc == UNAVAILABLE_RC:
            return True
        if isinstance(e, ConnectionError | TimeoutError):
            return True
        if {c.__name__ for c in type(e).__mro__} & TRANSIENT_NAMES:
            return True
    return False


def retry_if_transient(task_, task_run, state) -> bool:
    """Prefect retry_condition_fn: retry only a transient failure."""
    exc = state.data if isinstance(state.data, BaseException) else None
    if exc is None:
        try:
            exc = state.result(raise_on_failure=False)
        except Exception as e:  # noqa: BLE001 - the state's stored exception itself
            exc = e
    return is_transient(exc if isinstance(exc, BaseException) else None)


# ---------------------------------------------------------------- tasks


def call_main(module: str, argv: list[str]) -> int | str | None:
    """Run `python -m module ARGV` in this process: its main(argv), or main() with sys.argv set."""
    main = importlib.import_module(module).main
    try:
        if inspect.signature(main).parameters:
            return main(list(argv))
        with _ARGV_LOCK:
            saved, sys.argv = sys.argv, [module, *argv]
            try:
                return main()
            finally:
                sys.argv = saved
    except SystemExit as e:
        return e.code


def run_stage(name: str, module: str, argv: list[str]) -> dict:
    t0 = time.perf_counter()
    rc = call_main(module, argv)
    if rc not in (None, 0):
        raise StageFailed(name, rc)
    return {"stage": name, "seconds": round(time.perf_counter() - t0, 2)}


PER_RUN_CACHE = INPUTS + TASK_SOURCE + RUN_ID


@task(name="stage", retries=0, cache_policy=PER_RUN_CACHE, persist_result=True)
def stage_task(name: str, module: str, argv: list[str]) -> dict:
    """A local stage: its entry point with its dvc.yaml arguments. Cached per run only (flow retries)."""
    return run_stage(name, module, argv)


@task(
    name="remote-stage",
    retries=3,
    retry_delay_seconds=[10, 60, 300],
    retry_condition_fn=retry_if_transient,
    cache_policy=PER_RUN_CACHE,
    persist_result=True,
)
def remote_stage_task(name: str, module: str, argv: list[str]) -> dict:
    """A stage that may call a remote model (evaluate / refine with a VLM server): retried on transient errors."""
    return run_stage(name, module, argv)


# ---------------------------------------------------------------- fan-out stages


@dataclass
class Context:
    """What the fan-out stages need besides their dvc.yaml arguments."""

    params: Params
    cfg: FlowsConfig
    retry: dict = field(default_factory=dict)  # with_options of the remote tasks


def fan_out_semantic(stage: Stage, ctx: Context) -> dict:
    from flows.semantic import judge_shard_task, merge_task

    params, n = asdict(ctx.params.semantic_filter), ctx.cfg.semantic_shards
    ann = stage.arg("--annotations", "data/annotations.parquet")
    shard_dir = str(Path(stage.arg("--judged", "data/judged.parquet")).parent / "semantic_shards")
    shard = judge_shard_task.with_options(**ctx.retry)
    futures = [shard.submit(params, ann, k, n, shard_dir, ".") for k in range(n)]
    stats = [f.result() for f in futures]
    outputs = {
        k: stage.arg(f"--{k}") for k in ("judged", "rejects", "metrics", "run", "examples") if stage.arg(f"--{k}")
    }
    merged = merge_task(params, ann, shard_dir, n, outputs, ".", stage.arg("--geometric-retention"))
    return {"records_in": merged["records_in"], "kept": merged["kept"], "shards": len(stats)}


def fan_out_perturb(stage: Stage, ctx: Context) -> dict:
    from flows.curation import merge_task, perturb_shard_task, plan_task

    params = asdict(ctx.params.perturb)
    crops = stage.arg("--crops", "data/crops")
    shards = plan_task(stage.arg("--input", "data/judged.parquet"), ctx.params.perturb.shard_size)
    futures = [perturb_shard_task.submit(t, k, crops, params) for k, t in enumerate(shards)]
    summaries = [f.result() for f in futures]
    m = merge_task(
        sum(t.num_rows for t in shards),
        len(shards),
        crops,
        stage.arg("--out", "data/samples.parquet"),
        stage.arg("--rejects", "data/rejects_perturb.parquet"),
        stage.arg("--metrics", "metrics/perturb_distribution.json"),
        stage.arg("--plot"),
        params,
    )
    return {
        "n_samples": m["n_samples"],
        "shards": len(summaries),
        "shards_skipped": sum(s["skipped"] for s in summaries),
        "workers": sorted({s["worker"] for s in summaries}),
    }


def fan_out_cot(stage: Stage, ctx: Context) -> dict:
    from flows.cot import cot_merge_task, cot_shard_task

    params, n = asdict(ctx.params.cot), ctx.cfg.cot_shards
    samples = stage.arg("--samples", "data/samples.parquet")
    out = stage.arg("--out", "data/cot.parquet")
    shard_dir = str(Path(out).parent / "cot_shards")
    shard = cot_shard_task.with_options(**ctx.retry)
    futures = [
        shard.submit(params, samples, k, n, shard_dir, stage.arg("--cache"), stage.arg("--crops")) for k in range(n)
    ]
    for f in futures:
        f.result()
    s = cot_merge_task(
        params, samples, shard_dir, n, out, stage.arg("--rejects"), stage.arg("--metrics"), stage.arg("--run")
    )
    return {"records_in": s["records_in"], "kept": s["kept"], "shards": n}


FAN_OUT = {"semantic_filter": fan_out_semantic, "perturb": fan_out_perturb, "cot": fan_out_cot}


def run_one(stage: Stage, ctx: Context) -> dict:
    """One stage: its fan-out, or its entry point as a (remote or local) stage task."""
    t0 = time.perf_counter()
    if stage.name in FAN_OUT:
        out = FAN_OUT[stage.name](stage, ctx)
        return {"stage": stage.name, "seconds": round(time.perf_counter() - t0, 2), **out}
    if stage.name in REMOTE_STAGES:
        return remote_stage_task.with_options(**ctx.retry)(stage.name, stage.module, list(stage.argv))
    return stage_task.with_options(retries=ctx.cfg.stage_retries)(stage.name, stage.module, list(stage.argv))


@contextlib.contextmanager
def working_dir(path: Path) -> Iterator[None]:
    old = Path.cwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


@flow(name="refineany3d-pipeline")
def pipeline(
    params_path: str = "params.yaml",
    dvc_yaml: str = "dvc.yaml",
    only: list[str] | None = None,
    start: str | None = None,
    stop: str | None = None,
) -> list[dict]:
    """Run the selected dvc.yaml stages in order (cwd = dvc.yaml's folder); returns one summary per stage."""
    root = Path(dvc_yaml).resolve().parent
    params_abs = Path(params_path).resolve()
    with working_dir(root):
        params = Params.from_yaml(params_abs)
        cfg = params.flows
        ctx = Context(
            params,
            cfg,
            {
                "retries": cfg.remote_retries,
                "retry_delay_seconds": cfg.remote_retry_delays_s,
                "retry_condition_fn": retry_if_transient,
            },
        )
        stages = select(read_stages(root / "dvc.yaml"), only, start, stop)
        rel = os.path.relpath(params_abs, root)
        return [run_one(with_params(s, rel), ctx) for s in stages]


# ---------------------------------------------------------------- runner and command line


def make_runner(cfg: FlowsConfig):
    """The flow's task runner from params `flows` (flows.runners: threads, or Dask)."""
    return make_task_runner(cfg.runner, cfg.dask_workers, cfg.dask_address)


def run_pipeline(
    params_path: str = "params.yaml",
    dvc_yaml: str = "dvc.yaml",
    only: list[str] | None = None,
    start: str | None = None,
    stop: str | None = None,
    cfg: FlowsConfig | None = None,
):
    """The flow on the runner of `cfg` (default: params `flows`); returns its final State."""
    cfg = cfg or Params.from_yaml(params_path).flows
    runner = make_runner(cfg)
    return pipeline.with_options(task_runner=runner, retries=cfg.flow_retries)(
        params_path, dvc_yaml, only, start, stop, return_state=True
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", default="params.yaml")
    ap.add_argument("--dvc", default="dvc.yaml", help="the pipeline definition (stage commands, deps, outs)")
    ap.add_argument("--only", nargs="+", help="run only these stages (in pipeline order)")
    ap.add_argument("--from", dest="start", help="first stage to run")
    ap.add_argument("--to", dest="stop", help="last stage to run")
    ap.add_argument("--runner", choices=("threads", "dask"), help="override params flows.runner")
    ap.add_argument("--dask-address", help="override params flows.dask_address")
    ap.add_argument("--workers", type=int, help="override params flows.dask_workers")
    ap.add_argument("--list", action="store_true", help="print the stages in run order and exit")
    args = ap.parse_args(argv)
    if args.list:
        print("\n".join(s.name for s in select(read_stages(args.dvc), args.only, args.start, args.stop)))
        return 0
    cfg = Params.from_yaml(args.params).flows
    overrides = {
        k: v
        for k, v in (("runner", args.runner), ("dask_address", args.dask_address), ("dask_workers", args.workers))
        if v is not None
    }
    cfg = FlowsConfig(**{**asdict(cfg), **overrides})
    t0 = time.perf_counter()
    state = run_pipeline(args.params, args.dvc, args.only, args.start, args.stop, cfg)
    if not state.is_completed():
        print(f"pipeline: {state.name}: {state.message}", file=sys.stderr)
        return 1
    done = state.result()
    print(
        f"pipeline [{cfg.runner}]: {len(done)} stages in {time.perf_counter() - t0:.1f} s: "
        + ", ".join(f"{d['stage']} {d['seconds']:.1f} s" for d in done)
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
