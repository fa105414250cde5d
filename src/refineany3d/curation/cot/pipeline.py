"""Stage `cot`: a chain-of-thought reasoning target for every training sample (paper App.
"Chain-of-Thought Reasoning Targets").

Two models split the work, behind two interfaces:
  * a **captioner** (a VLM in the paper) names the object of a crop and its salient appearance
    ("a black car viewed from behind on a street"); it never judges the wireframe;
  * a **composer** (a text LLM) writes the four steps from the caption and the sample metadata
    (category, GT direction, GT magnitude, framing, scene hint):
    Identify -> Recall (skipped in 30 %) -> Visual evidence -> Decision.

Per sample the framing (size-only / enclosure-only / mixed, weights 0.4 / 0.4 / 0.2) and the
recall skip are drawn from a per-sample RNG seeded by (seed, sample_id), so the output is
deterministic. Every CoT is validated (`validate_cot`): no number with a unit outside the Recall
step, an approximate and hedged Recall, a non-mixed framing never using the other framing's
vocabulary (SIZE_TERMS / ENCLOSURE_TERMS), a decision that states exactly the GT direction and
magnitude, and a target that ends with the canonical Action line. An invalid CoT is composed
again (with the reason as feedback) up to `max_attempts` times, then rejected with the reason.

Backends: `template` = the offline stand-ins (`TemplateCaptioner` "template-standin-captioner",
`TemplateComposer` "template-standin", in cot/templates.py), `openai` = two OpenAI-compatible
chat models (cot/remote.py). The training target is `cot_text + "\\n" + action_line`.

Run as the DVC stage `python -m stages.cot`, or call `run_cot_stage` (the Prefect flow
`flows/cot.py` calls `run_cot_shard` + `merge_cot_shards`).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import re
import threading
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from ...actions import ALL_ACTIONS, Action, Direction, Magnitude, action_line, target_action
from ...config import CotConfig
from ...errors import DataError
from ...io.atomic import atomic_write_json
from ...io.tables import parquet_bytes, write_parquet
from ...provenance import git_sha
from .core import (
    ENCLOSURE_TERMS,
    FRAMINGS,
    OPTIONAL_COLUMNS,
    REQUIRED_COLUMNS,
    SIZE_TERMS,
    STAGE,
    BadAnswer,
    Captioner,
    CaptionRequest,
    CaptionUnavailable,
    Composer,
    CotSteps,
    CotTarget,
    compose_target_text,
    draw_framing,
    draw_recall_skipped,
    normalise_caption,
    sample_rng,
    scene_regime,
    stable_int,
    validate_caption,
    validate_cot,
    viewpoint,
)


# ---------------------------------------------------------------------------------------------
# Reading samples
# ---------------------------------------------------------------------------------------------
def read_samples(path: str | Path) -> pa.Table:
    path = Path(path)
    if not path.exists():
        raise DataError(path, None, "samples table not found (run the `perturb` stage first)")
    table = pq.read_table(path)
    missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
    if missing:
        raise DataError(path, "schema", f"missing columns {missing}")
    return table


def table_rows(table: pa.Table) -> list[dict]:
    cols = [c for c in REQUIRED_COLUMNS + OPTIONAL_COLUMNS if c in table.column_names]
    data = [table.column(c).to_pylist() for c in cols] + [list(range(table.num_rows))]
    keys = cols + ["_row"]
    return [dict(zip(keys, vals)) for vals in zip(*data)]


def row_action(row: dict) -> Action:
    """The GT action of a row; ValueError when direction / magnitude / tokens / r disagree."""
    try:
        action = Action(Direction(int(row["target_direction"])), Magnitude(int(row["target_magnitude"])))
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"invalid target direction/magnitude ({row['target_direction']}, " f"{row['target_magnitude']}): {exc}"
        ) from None
    if row["target_tokens"] != action.tokens:
        raise ValueError(f"target_tokens {row['target_tokens']!r} disagree with direction/magnitude ({action.tokens})")
    r = row.get("r")
    if r is not None and math.isfinite(r) and target_action(float(r)) != action:
        raise ValueError(f"target {action.tokens} disagrees with r = {r:.4f} ({target_action(float(r)).tokens})")
    return action


def resolve_crop(crop_path: str, crop_root: Path | None) -> Path:
    p = Path(crop_path)
    if p.is_absolute() or crop_root is None:
        return p
    return crop_root / p


def caption_request(row: dict, crop_root: Path | None) -> CaptionRequest:
    """The crop of a row (crop_path relative to crop_root, perturb's crops folder) and its GT box
    (gt_center_cam when present; center_cam lies on the same camera ray, so hints agree)."""
    center = np.asarray(row.get("gt_center_cam") or row["center_cam"], dtype=np.float64)  # (3,)
    R = np.asarray(row["R_cam"], dtype=np.float64).reshape(3, 3)
    category, dataset = str(row["category_name"]), str(row["dataset"] or "")
    return CaptionRequest(
        key=f"ann{int(row['ann_id'])}",
        ann_id=int(row["ann_id"]),
        category=category,
        crop_path=resolve_crop(str(row["crop_path"]), crop_root),
        crop={k: row[k] for k in ("crop_x0", "crop_y0", "crop_scale", "crop_size")},
        K=np.asarray(row["K"], dtype=np.float64).reshape(3, 3),
        center_cam=center,
        dimensions=np.asarray(row["dimensions"], dtype=np.float64),
        R_cam=R,
        dataset=dataset,
        scene=scene_regime(dataset, category),
        viewpoint=viewpoint(center, R, category),
    )


# ---------------------------------------------------------------------------------------------
# Generation
# ---------------------------------------------------------------------------------------------
@dataclass
class CotContext:
    cfg: CotConfig
    captioner: Captioner
    composer: Composer
    crop_root: Path | None
    source: str


def reject_record(row: dict, source: str, reason: str) -> dict:
    return {
        "stage": STAGE,
        "ann_id": int(row["ann_id"]) if row.get("ann_id") is not None else -1,
        "sample_id": str(row.get("sample_id") or ""),
        "record": f"{source}: row {row['_row']} (sample {row.get('sample_id')})",
        "reason": reason,
        "_row": row["_row"],
    }


def caption_with_retries(req: CaptionRequest, ctx: CotContext) -> tuple[str | None, str]:
    """(caption, "") or (None, reason)."""
    feedback = ""
    for attempt in range(1, ctx.cfg.max_attempts + 1):
        try:
            caption = normalise_caption(ctx.captioner.caption(req, attempt, feedback))
        except CaptionUnavailable as exc:
            return None, f"caption unavailable: {exc}"
        except BadAnswer as exc:
            problems = [f"unusable caption answer: {exc}"]
        else:
            problems = validate_caption(caption)
            if not problems:
                return caption, ""
        feedback = problems[0]
    return None, f"caption invalid after {ctx.cfg.max_attempts} attempts: {feedback}"


def compose_sample(row: dict, caption: str, req: CaptionRequest, ctx: CotContext) -> tuple[dict | None, dict | None]:
    """(kept record, None) or (None, reject record) for one sample."""
    try:
        action = row_action(row)
    except ValueError as exc:
        return None, reject_record(row, ctx.source, str(exc))
    sid = str(row["sample_id"])
    rng = sample_rng(ctx.cfg.seed, sid)
    framing = draw_framing(rng, ctx.cfg.framing_weights)
    available = ctx.composer.can_recall(req.category)
    skipped = draw_recall_skipped(rng, ctx.cfg.recall_skip) or not available
    target = CotTarget(
        sid, int(row["ann_id"]), req.category, action, framing, skipped, caption, req.scene, req.viewpoint
    )
    feedback = ""
    for attempt in range(1, ctx.cfg.max_attempts + 1):
        try:
            steps = ctx.composer.compose(target, attempt, feedback, rng)
        except BadAnswer as exc:
            problems = [f"unusable composer answer: {exc}"]
        else:
            text = compose_target_text(steps, action)
            problems = validate_cot(steps, text, target)
            if not problems:
                return kept_record(row, target, steps, text, attempt, available, ctx), None
        feedback = problems[0]
    return None, reject_record(row, ctx.source, f"invalid CoT after {ctx.cfg.max_attempts} attempts: {feedback}")


def kept_record(
    row: dict, target: CotTarget, steps: CotSteps, text: str, attempts: int, recall_available: bool, ctx: CotContext
) -> dict:
    return {
        "sample_id": target.sample_id,
        "ann_id": target.ann_id,
        "framing": target.framing,
        "recall_skipped": target.recall_skipped,
        "recall_available": recall_available,
        "caption": target.caption,
        "identify": steps.identify,
        "recall": steps.recall,
        "evidence": steps.evidence,
        "decision": steps.decision,
        "cot_text": text.rsplit("\n", 1)[0],
        "action_line": action_line(target.action),
        "target_text": text,
        "captioner_backend": ctx.captioner.backend_id,
        "composer_backend": ctx.composer.backend_id,
        "attempts": attempts,
        "_row": row["_row"],
    }


def process_group(rows: list[dict], ctx: CotContext) -> list[tuple[dict | None, dict | None]]:
    """All samples of one annotation: one caption of the shared crop, then one CoT per sample."""
    try:
        req = caption_request(rows[0], ctx.crop_root)
    except (TypeError, ValueError, KeyError) as exc:
        return [(None, reject_record(r, ctx.source, f"bad sample metadata: {exc}")) for r in rows]
    caption, reason = caption_with_retries(req, ctx)
    if caption is None:
        return [(None, reject_record(r, ctx.source, reason)) for r in rows]
    return [compose_sample(r, caption, req, ctx) for r in rows]


def group_rows(rows: list[dict]) -> list[list[dict]]:
    """Rows grouped by (ann_id, crop_path), groups in order of first appearance."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["ann_id"], r["crop_path"]), []).append(r)
    return list(groups.values())


@dataclass
class CotResult:
    kept: pa.Table
    rejects: pa.Table
    stats: dict
    kept_rows: np.ndarray  # (n_kept,) input row of each kept record
    rejects_rows: np.ndarray  # (n_rejected,) input row of each reject


def generate_cot(
    samples: pa.Table,
    cfg: CotConfig,
    captioner: Captioner,
    composer: Composer,
    crop_root: Path | None = None,
    source: str = "samples.parquet",
    progress: bool = True,
) -> CotResult:
    """CoT for every row of `samples`; every row ends kept or rejected (records in = kept + rejected)."""
    ctx = CotContext(cfg, captioner, composer, crop_root, source)
    groups = group_rows(table_rows(samples))
    kept, rejected = [], []
    with group_mapper(ctx, len(groups)) as mapper:  # forks (if at all) before tqdm starts its monitor thread
        bar = tqdm(total=samples.num_rows, desc="cot", unit="sample", disable=not progress)
        for outcomes in mapper(groups):
            for k, r in outcomes:
                (kept if k is not None else rejected).append(k if k is not None else r)
            bar.update(len(outcomes))
        bar.close()
    kept.sort(key=lambda r: r["_row"])
    rejected.sort(key=lambda r: r["_row"])
    kept_t, rej_t = kept_table(kept), rejects_table(rejected)
    return CotResult(
        kept_t,
        rej_t,
        cot_stats(kept_t, rej_t, samples.num_rows, captioner, composer),
        np.array([r["_row"] for r in kept], dtype=np.int64),
        np.array([r["_row"] for r in rejected], dtype=np.int64),
    )


CHUNK_GROUPS = 64  # annotations per task of the template process pool
_WORKER_CTX: CotContext | None = None


@contextmanager
def group_mapper(ctx: CotContext, n_groups: int):
    """A function mapping groups to their outcome lists, in order: threads for remote backends (I/O
    bound), forked processes for the stand-ins (CPU bound; `cfg.workers`), in-process otherwise."""
    remote = not (ctx.captioner.is_standin and ctx.composer.is_standin)
    if remote and ctx.cfg.concurrency > 1:
        with ThreadPoolExecutor(max_workers=ctx.cfg.concurrency, thread_name_prefix="cot") as pool:
            yield lambda groups: pool.map(lambda g: process_group(g, ctx), groups)
    elif (
        not remote
        and ctx.cfg.workers > 1
        and n_groups > CHUNK_GROUPS
        and "fork" in mp.get_all_start_methods()
        and threading.current_thread() is threading.main_thread()
    ):
        with mp.get_context("fork").Pool(ctx.cfg.workers, initializer=_init_worker, initargs=(ctx,)) as pool:

            def run(groups: list[list[dict]]):
                chunks = [groups[i : i + CHUNK_GROUPS] for i in range(0, len(groups), CHUNK_GROUPS)]
                for outs in pool.imap(_process_chunk, chunks):
                    yield from outs

            yield run
    else:
        yield lambda groups: (process_group(g, ctx) for g in groups)


def _init_worker(ctx: CotContext) -> None:
    global _WORKER_CTX
    _WORKER_CTX = ctx


def _process_chunk(groups: list[list[dict]]) -> list[list[tuple[dict | None, dict | None]]]:
    assert _WORKER_CTX is not None
    return [process_group(g, _WORKER_CTX) for g in groups]


# ---------------------------------------------------------------------------------------------
# Tables, stats, run description
# ---------------------------------------------------------------------------------------------
KEPT_SCHEMA = pa.schema(
    [
        ("sample_id", pa.string()),
        ("ann_id", pa.int64()),
        ("framing", pa.string()),
        ("recall_skipped", pa.bool_()),
        ("recall_available", pa.bool_()),
        ("caption", pa.string()),
        ("identify", pa.string()),
        ("recall", pa.string()),
        ("evidence", pa.string()),
        ("decision", pa.string()),
        ("cot_text", pa.string()),
        ("action_line", pa.string()),
        ("target_text", pa.string()),
        ("captioner_backend", pa.string()),
        ("composer_backend", pa.string()),
        ("attempts", pa.int32()),
    ]
)
REJECTS_SCHEMA = pa.schema(
    [
        ("stage", pa.string()),
        ("ann_id", pa.int64()),
        ("sample_id", pa.string()),
        ("record", pa.string()),
        ("reason", pa.string()),
    ]
)


def _table(records: list[dict], schema: pa.Schema) -> pa.Table:
    return pa.table({f.name: pa.array([r[f.name] for r in records], type=f.type) for f in schema}, schema=schema)


def kept_table(records: list[dict]) -> pa.Table:
    return _table(records, KEPT_SCHEMA)


def rejects_table(records: list[dict]) -> pa.Table:
    return _table(records, REJECTS_SCHEMA)


def shares(counter: Counter, keys: Sequence[str], n: int) -> dict[str, float]:
    return {k: (counter.get(k, 0) / n if n else 0.0) for k in keys}


def reason_class(reason: str) -> str:
    """The reason without its quoted specifics, so reasons group in the stats."""
    return re.sub(r"'[^']*'|\"[^\"]*\"|-?\d+(?:\.\d+)?", "…", reason)[:120]


def cot_stats(kept: pa.Table, rejects: pa.Table, n_in: int, captioner: Any, composer: Any) -> dict:
    """metrics/cot_stats.json: counts, framing shares, recall-skip rate, action distribution, backends."""
    n = kept.num_rows
    framing = Counter(kept.column("framing").to_pylist())
    actions = Counter(line.removeprefix("Action: ") for line in kept.column("action_line").to_pylist())
    texts = kept.column("cot_text").to_pylist()
    attempts = Counter(kept.column("attempts").to_pylist())
    tokens = [a.tokens for a in ALL_ACTIONS]
    return {
        "stage": STAGE,
        "records_in": int(n_in),
        "kept": n,
        "rejected": rejects.num_rows,
        "records_balance_ok": n + rejects.num_rows == n_in,
        "captioner_backend": captioner.backend_id,
        "captioner_is_standin": bool(captioner.is_standin),
        "composer_backend": composer.backend_id,
        "composer_is_standin": bool(composer.is_standin),
        "framing_shares": shares(framing, FRAMINGS, n),
        "recall_skip_rate": (sum(kept.column("recall_skipped").to_pylist()) / n) if n else 0.0,
        "recall_unavailable": n - sum(kept.column("recall_available").to_pylist()),
        "action_counts": {t: actions.get(t, 0) for t in tokens},
        "action_shares": shares(actions, tokens, n),
        "attempts_histogram": {str(k): v for k, v in sorted(attempts.items())},
        "distinct_cot_ratio": (len(set(texts)) / n) if n else 0.0,
        "mean_words": (sum(len(t.split()) for t in texts) / n) if n else 0.0,
        "reject_reasons": dict(Counter(reason_class(r) for r in rejects.column("reason").to_pylist()).most_common(20)),
    }


def describe_run(cfg: CotConfig, captioner: Captioner, composer: Composer, samples_path: str, n_in: int) -> dict:
    """data/cot_run.json: what produced this cot.parquet (params, backends, models, prompts + hashes, git)."""
    return {
        "stage": STAGE,
        "samples": str(samples_path),
        "records_in": int(n_in),
        "params": asdict(cfg),
        "captioner": captioner.describe(),
        "composer": composer.describe(),
        "git_sha": git_sha(),
        "size_terms": list(SIZE_TERMS),
        "enclosure_terms": list(ENCLOSURE_TERMS),
    }


def make_backends(cfg: CotConfig, cache_dir: str | Path | None) -> tuple[Captioner, Composer]:
    """The configured captioner and composer (`template` stand-ins or `openai` chat models)."""
    if cfg.backend == "template":
        from .templates import TemplateCaptioner, TemplateComposer

        return TemplateCaptioner(), TemplateComposer()
    from ...io.responses import ResponseCache
    from .remote import OpenAICaptioner, OpenAIComposer

    cache = ResponseCache(cache_dir) if cache_dir else None
    return OpenAICaptioner(cfg.captioner, cache, cfg.seed), OpenAIComposer(cfg.composer, cache, cfg.seed)


def close_backends(*backends: object) -> None:
    for b in backends:
        close = getattr(b, "close", None)
        if close:
            close()


def run_cot_stage(
    cfg: CotConfig,
    samples_path: str | Path,
    out_path: str | Path,
    rejects_path: str | Path,
    metrics_path: str | Path,
    run_path: str | Path,
    cache_dir: str | Path | None = None,
    crop_root: str | Path | None = None,
    progress: bool = True,
) -> dict:
    """The whole stage: read samples, caption + compose + validate, write the four outputs atomically."""
    samples = read_samples(samples_path)
    captioner, composer = make_backends(cfg, cache_dir)
    try:
        result = generate_cot(
            samples, cfg, captioner, composer, Path(crop_root) if crop_root else None, Path(samples_path).name, progress
        )
        result.stats["requests"] = request_counts(captioner, composer)
        run = describe_run(cfg, captioner, composer, str(samples_path), samples.num_rows)
    finally:
        close_backends(captioner, composer)
    write_parquet(result.kept, out_path)
    write_parquet(result.rejects, rejects_path)
    atomic_write_json(metrics_path, result.stats, indent=2)
    atomic_write_json(run_path, run, indent=2)
    return result.stats


def request_counts(captioner: object, composer: object) -> dict:
    """HTTP requests made (retries included) and cache hits, per role."""
    return {
        role: {
            "backend": getattr(b, "backend_id", "?"),
            "requests": int(getattr(b, "requests_made", 0)),
            "cache_hits": int(getattr(b, "cache_hits", 0)),
        }
        for role, b in (("captioner", captioner), ("composer", composer))
    }


# ---------------------------------------------------------------------------------------------
# Shards (the Prefect flow fans these out; annotations never straddle two shards)
# ---------------------------------------------------------------------------------------------
def shard_of(ann_ids: Sequence[int], n_shards: int) -> np.ndarray:
    return np.array([stable_int("shard", int(a)) % n_shards for a in ann_ids], dtype=np.int64)  # (N,)


def shard_paths(shard_dir: str | Path, shard: int, n_shards: int) -> tuple[Path, Path, Path]:
    stem = Path(shard_dir) / f"shard-{shard:05d}-of-{n_shards:05d}"
    return stem.with_suffix(".cot.parquet"), stem.with_suffix(".rejects.parquet"), stem.with_suffix(".stats.json")


def run_cot_shard(
    cfg: CotConfig,
    samples_path: str | Path,
    shard: int,
    n_shards: int,
    shard_dir: str | Path,
    cache_dir: str | Path | None = None,
    crop_root: str | Path | None = None,
) -> Path:
    """One shard's kept / rejected tables (with the input row index, for the merge) under shard_dir."""
    samples = read_samples(samples_path)
    rows_idx = np.flatnonzero(shard_of(samples.column("ann_id").to_pylist(), n_shards) == shard)
    part = samples.take(pa.array(rows_idx, type=pa.int64()))
    cfg = replace(cfg, workers=1)  # the shard is the unit of parallelism (no fork inside a flow's threads)
    captioner, composer = make_backends(cfg, cache_dir)
    try:
        res = generate_cot(
            part,
            cfg,
            captioner,
            composer,
            Path(crop_root) if crop_root else None,
            Path(samples_path).name,
            progress=False,
        )
        requests = request_counts(captioner, composer)
    finally:
        close_backends(captioner, composer)
    kept_p, rej_p, stats_p = shard_paths(shard_dir, shard, n_shards)
    write_parquet(res.kept.append_column("_row", pa.array(rows_idx[res.kept_rows], type=pa.int64())), kept_p)
    write_parquet(res.rejects.append_column("_row", pa.array(rows_idx[res.rejects_rows], type=pa.int64())), rej_p)
    atomic_write_json(stats_p, {"shard": shard, "records_in": part.num_rows, "requests": requests})
    return kept_p


def merge_cot_shards(
    cfg: CotConfig,
    samples_path: str | Path,
    shard_dir: str | Path,
    n_shards: int,
    out_path: str | Path,
    rejects_path: str | Path,
    metrics_path: str | Path,
    run_path: str | Path,
) -> dict:
    """Concatenate the shards in input order and write the stage's outputs (same as run_cot_stage)."""
    n_in = pq.read_metadata(samples_path).num_rows
    kept, rej, requests = [], [], {}
    for s in range(n_shards):
        kp, rp, sp = shard_paths(shard_dir, s, n_shards)
        kept.append(pq.read_table(kp))
        rej.append(pq.read_table(rp))
        for role, c in json.loads(Path(sp).read_text())["requests"].items():
            agg = requests.setdefault(role, {"backend": c["backend"], "requests": 0, "cache_hits": 0})
            agg["requests"] += c["requests"]
            agg["cache_hits"] += c["cache_hits"]
    kept_t = _sorted_without_row(pa.concat_tables(kept)).cast(KEPT_SCHEMA)
    rej_t = _sorted_without_row(pa.concat_tables(rej)).cast(REJECTS_SCHEMA)
    captioner, composer = make_backends(cfg, None)
    stats = cot_stats(kept_t, rej_t, n_in, captioner, composer) | {"requests": requests, "shards": n_shards}
    run = describe_run(cfg, captioner, composer, str(samples_path), n_in) | {"shards": n_shards}
    close_backends(captioner, composer)
    write_parquet(kept_t, out_path)
    write_parquet(rej_t, rejects_path)
    atomic_write_json(metrics_path, stats, indent=2)
    atomic_write_json(run_path, run, indent=2)
    return stats


def _sorted_without_row(table: pa.Table) -> pa.Table:
    order = np.argsort(np.asarray(table.column("_row").to_pylist(), dtype=np.int64), kind="stable")
    return table.take(pa.array(order, type=pa.int64())).drop_columns(["_row"])


__all__ = [
    "CHUNK_GROUPS",
    "CotContext",
    "CotResult",
    "KEPT_SCHEMA",
    "REJECTS_SCHEMA",
    "caption_request",
    "caption_with_retries",
    "close_backends",
    "compose_sample",
    "cot_stats",
    "describe_run",
    "generate_cot",
    "group_mapper",
    "group_rows",
    "kept_record",
    "kept_table",
    "make_backends",
    "merge_cot_shards",
    "parquet_bytes",
    "process_group",
    "read_samples",
    "reason_class",
    "reject_record",
    "rejects_table",
    "request_counts",
    "resolve_crop",
    "row_action",
    "run_cot_shard",
    "run_cot_stage",
    "shard_of",
    "shard_paths",
    "shares",
    "table_rows",
    "write_parquet",
]
