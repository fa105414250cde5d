"""The scheduled auto-labeling job: new inbox images -> auto-label -> refine -> Omni3D JSON in the outbox.

    python -m flows.autolabel --once [--inbox DIR --outbox DIR --ledger FILE --backend SPEC]   one run, no server
    python -m flows.autolabel --serve [--cron "0 * * * *"] [--interval S]      the deployment (needs a server)
    python -m flows.autolabel --status                                         the ledger's counts and failures

Settings: params.yaml `autolabel_job` (inbox, outbox, ledger, backend, cron, lease, attempts) and
`autolabel` (the lift: depth-map statistics, yaw / dims fitting). The per-image work is the
library's (refineany3d.jobs.inbox.process_item: the auto-labeler of refineany3d.autolabel, then
refineany3d.refine with any make_decider backend); this flow only claims, runs and records.

Exactly once: each image (by the sha256 of its image, sidecar and depth bytes) goes through the
SQLite ledger (refineany3d.jobs.ledger): claim -> process -> write the outbox file atomically ->
done. A rerun skips done images; an image claimed by a run that was killed is taken over; an
output written just before a crash is recognised and marked done without processing again; a
failed image is retried by the next runs up to `max_attempts` (then listed by --status). Two
runs at once never take the same image (the claim is one SQLite transaction).

Schedules need a running Prefect server (docs/orchestration.md, step by step):
    prefect server start                                         # terminal 1 (UI at :4200)
    export PREFECT_API_URL=http://127.0.0.1:4200/api             # terminal 2
    python -m flows.autolabel --serve                            # deployment 'autolabel-inbox/autolabel-inbox'
`--serve` keeps running and starts a flow run (in a subprocess) at every cron tick; Ctrl-C pauses
the deployment. Test hook: REFINEANY3D_JOB_CRASH_AFTER=N kills this process (SIGKILL) right
after the N-th image of a run is marked done (the reliability tests use it).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import signal
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import flows  # noqa: F401  (sets the Prefect environment before prefect is imported)

# isort: split
from prefect import flow, task
from prefect.cache_policies import NO_CACHE

from flows.pipeline import retry_if_transient
from refineany3d.config import AutolabelConfig, AutolabelJobConfig, Params, build_dataclass
from refineany3d.jobs.inbox import InboxItem, cached_backend, output_complete, output_path, process_item, scan_inbox
from refineany3d.jobs.ledger import Ledger

DEPLOYMENT = "autolabel-inbox"


def crash_point(finished: int) -> None:
    """Test hook: SIGKILL this process once `finished` reaches REFINEANY3D_JOB_CRASH_AFTER (unset: never)."""
    limit = int(os.environ.get("REFINEANY3D_JOB_CRASH_AFTER", "0") or 0)
    if limit and finished >= limit:
        os.kill(os.getpid(), signal.SIGKILL)


@task(
    name="autolabel-image",
    retries=2,
    retry_delay_seconds=30,
    retry_condition_fn=retry_if_transient,
    cache_policy=NO_CACHE,
)
def image_task(item: InboxItem, job: dict, autolabel: dict, priors) -> dict:
    """One image (refineany3d.jobs.inbox.process_item); retried only on transient (remote backend) errors."""
    cfg = build_dataclass(AutolabelJobConfig, job, "autolabel_job")
    return process_item(
        item,
        cfg.inbox,
        cfg.outbox,
        cfg.work_dir,
        cached_backend(cfg.backend),
        build_dataclass(AutolabelConfig, autolabel, "autolabel"),
        priors,
        cfg.t_max,
        cfg.threads,
    )


@task(name="size-priors", retries=0, cache_policy=NO_CACHE)
def priors_task(autolabel: dict, patterns: list[str]):
    """The lift's size priors from the prior dataset files (refineany3d.autolabel.run.load_priors)."""
    from refineany3d.autolabel.run import load_priors

    cfg = build_dataclass(AutolabelConfig, autolabel, "autolabel")
    files = sorted(Path(p) for pat in patterns for p in glob.glob(pat))
    if not files and not cfg.priors_file:
        raise FileNotFoundError(
            f"no size-prior dataset files match {patterns} (autolabel_job.priors_from); "
            "run `dvc repro data` or set autolabel.priors_file"
        )
    return load_priors(cfg, files)


def needs_priors(items: list[InboxItem]) -> bool:
    for it in items:
        try:
            if "objects" in json.loads(it.sidecar.read_text()):
                return True
        except (OSError, ValueError):
            continue
    return False


def handle(item: InboxItem, led: Ledger, job: AutolabelJobConfig, autolabel: dict, priors) -> str:
    """Claim -> (recover | process) -> done / failed; returns what happened."""
    claim = led.claim(item.digest, item.name)
    if not claim.ok:
        return f"skipped-{claim.reason}"
    out = output_path(job.outbox, item)
    if output_complete(out, item.digest):
        led.done(item.digest, str(out), recovered=True)
        return "recovered"
    state = image_task.with_options(retries=job.retries, retry_delay_seconds=job.retry_delay_s)(
        item, asdict(job), autolabel, priors, return_state=True
    )
    if state.is_completed():
        led.done(item.digest, str(out))
        return "done"
    led.fail(item.digest, f"{state.name}: {state.message}")
    return "failed"


@flow(name=DEPLOYMENT)
def autolabel_inbox(
    params_path: str = "params.yaml",
    inbox: str | None = None,
    outbox: str | None = None,
    ledger: str | None = None,
    backend: str | None = None,
    max_items: int | None = None,
) -> dict:
    """One pass over the inbox: every image not yet done is claimed, processed and recorded."""
    params = Params.from_yaml(params_path)
    over = {
        k: v
        for k, v in (
            ("inbox", inbox),
            ("outbox", outbox),
            ("ledger", ledger),
            ("backend", backend),
            ("max_items", max_items),
        )
        if v is not None
    }
    job = replace(params.autolabel_job, **over)
    items, waiting = scan_inbox(job.inbox)
    autolabel = asdict(params.autolabel)
    counts: dict[str, int] = {}
    with Ledger(job.ledger, lease_s=job.lease_s, max_attempts=job.max_attempts) as led:
        todo = [it for it in items if led.state(it.digest) != "done"]
        todo = todo[: job.max_items] if job.max_items else todo
        priors = priors_task(autolabel, job.priors_from) if needs_priors(todo) else None
        for item in todo:
            what = handle(item, led, job, autolabel, priors)
            counts[what] = counts.get(what, 0) + 1
            crash_point(counts.get("done", 0) + counts.get("recovered", 0))
        ledger_counts = led.counts()
    return {
        "inbox": len(items),
        "already_done": len(items) - len(todo),
        "waiting_for_sidecar": waiting,
        **counts,
        "ledger": ledger_counts,
    }


# ---------------------------------------------------------------- command line


def serve(params_path: str, cron: str | None, interval: float | None, overrides: dict) -> None:
    """Serve the deployment with its schedule (blocks; Ctrl-C pauses it)."""
    from prefect.schedules import Cron, Interval

    job = Params.from_yaml(params_path).autolabel_job
    schedule = Interval(interval) if interval else Cron(cron or job.cron, timezone=job.timezone)
    autolabel_inbox.serve(
        name=DEPLOYMENT,
        schedule=schedule,
        global_limit=1,
        parameters={"params_path": str(Path(params_path).resolve()), **overrides},
        description="inbox -> auto-label -> refine -> outbox (flows/autolabel.py)",
    )


def status(params_path: str, ledger: str | None) -> int:
    job = Params.from_yaml(params_path).autolabel_job
    with Ledger(ledger or job.ledger) as led:
        print(json.dumps({"ledger": str(led.path), **led.counts()}))
        for row in led.rows("failed") + led.rows("claimed"):
            print(f"{row['state']:8s} {row['name']} attempts={row['attempts']} {row['error'] or row['owner']}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--once", action="store_true", help="one pass over the inbox, then exit (no server needed)")
    mode.add_argument("--serve", action="store_true", help="serve the scheduled deployment (needs PREFECT_API_URL)")
    mode.add_argument("--status", action="store_true", help="print the ledger's counts and its failed / claimed items")
    ap.add_argument("--params", default="params.yaml")
    for name in ("inbox", "outbox", "ledger", "backend"):
        ap.add_argument(f"--{name}", help=f"override params autolabel_job.{name}")
    ap.add_argument("--max-items", type=int, help="override params autolabel_job.max_items")
    ap.add_argument("--cron", help="--serve: override params autolabel_job.cron")
    ap.add_argument("--interval", type=float, help="--serve: an interval schedule (seconds) instead of the cron")
    args = ap.parse_args(argv)
    if args.status:
        return status(args.params, args.ledger)
    overrides = {
        k: getattr(args, k)
        for k in ("inbox", "outbox", "ledger", "backend", "max_items")
        if getattr(args, k) is not None
    }
    if args.serve:
        serve(args.params, args.cron, args.interval, overrides)
        return 0
    t0 = time.perf_counter()
    state = autolabel_inbox(args.params, return_state=True, **overrides)
    if not state.is_completed():
        print(f"autolabel: {state.name}: {state.message}", file=sys.stderr)
        return 1
    s = state.result()
    print(
        f"autolabel: {s['inbox']} images in the inbox ({s['already_done']} done before, "
        f"{len(s['waiting_for_sidecar'])} waiting for a sidecar): {s.get('done', 0)} processed, "
        f"{s.get('recovered', 0)} recovered, {s.get('failed', 0)} failed in {time.perf_counter() - t0:.1f} s; "
        f"ledger {s['ledger']}"
    )
    return 1 if s.get("failed") else 0


if __name__ == "__main__":
    raise SystemExit(main())
