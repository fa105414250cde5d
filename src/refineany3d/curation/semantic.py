"""Stage `semantic_filter`: a VLM judgment per annotation and the paper's keep rule.

Paper App. "Data Curation Details" -> "VLM-based semantic filter". For every row of
`data/annotations.parquet` (the geometric filter's survivors) we cut the 336 x 336 crop centred
on bbox2D_tight (else bbox2D_proj) with a 1.5x margin, draw that 2D box in red
(refineany3d.render: the same crop the rest of the pipeline uses), and ask the configured judge
(judges/: OpenAI-compatible server, local transformers checkpoint, or the offline heuristic
STAND-IN) for a structured `Judgment`. Kept rows go to `data/judged.parquet` with every input
column plus the judgment columns; every other row goes to `data/rejects_semantic.parquet`
(stage "semantic_filter", reason = the first failing field, a malformed answer, an unreadable
image or a missing 2D box). Records in = kept + rejected, checked before anything is written.
Also written: the per-dataset retention table (after geometric -> after semantic, as the paper's
table) in metrics/retention_semantic.json (+ .md), the run description (resolved params,
backend, model, prompt text and hash, git SHA) and a contact sheet of judged crops.

If the judge cannot be reached for some rows after its retries, everything else is judged and
cached, then `JudgeUnavailable` is raised (no output is written): a rerun (or the Prefect task
retry) asks only for the missing rows. Run as `python -m stages.semantic_filter`, call
`run_semantic_filter`, or fan out over shards with flows/semantic.py (`judge_shard` +
`merge_shards`).
"""

from __future__ import annotations

import json
import logging
import zlib
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from ..config import SemanticFilterConfig
from ..errors import DataError
from ..io.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text
from ..io.tables import write_parquet
from ..provenance import git_revision
from ..render import CROP_MARGIN, CROP_SIZE, CropTransform, crop_image, draw_box2d
from .judges import (
    GRADED_FIELDS,
    Judge,
    JudgeOutcome,
    JudgeRequest,
    JudgeUnavailable,
    keep_decision,
    make_judge,
    prompt_hash,
    prompt_spec,
)
from .judges.base import is_set_box

log = logging.getLogger(__name__)
STAGE = "semantic_filter"
REQUIRED_COLUMNS = ("ann_id", "dataset", "image_root", "file_path", "category_name", "bbox2D_tight", "bbox2D_proj")
META_COLUMNS = ("visibility", "truncation", "iou_tight_proj")
REJECT_SCHEMA = pa.schema(
    [
        ("stage", pa.string()),
        ("ann_id", pa.int64()),
        ("sample_id", pa.string()),
        ("record", pa.string()),
        ("reason", pa.string()),
    ]
)  # docs/data_contracts.md
JUDGMENT_SCHEMA = pa.schema(
    [
        ("judge_backend", pa.string()),
        ("judge_model", pa.string()),
        ("judge_stand_in", pa.bool_()),
        ("judge_prompt_hash", pa.string()),
        ("judge_box_source", pa.string()),
        ("recognizable", pa.bool_()),
        ("predicted_category", pa.string()),
        ("category_agreement", pa.string()),
        ("occlusion", pa.string()),
        ("edge_truncation", pa.string()),
        ("box_tightness", pa.string()),
        ("image_quality", pa.string()),
        ("judge_rationale", pa.string()),
        ("keep_reason", pa.string()),
    ]
)
ROW = "_row"  # position in the input table; kept in shard files, dropped from the final outputs
UNAVAILABLE_ABORT = 1.0  # a chunk with this fraction of unreachable answers stops the shard early


@dataclass
class ShardResult:
    """Kept rows (input columns + judgment columns + _row), reject rows (+ _row) and counters."""

    kept: pa.Table
    rejects: pa.Table
    stats: dict = field(default_factory=dict)


@dataclass
class _Acc:
    """What judging collects while it walks the chunks."""

    kept_rows: list[int] = field(default_factory=list)
    kept_cols: list[dict] = field(default_factory=list)
    rejects: list[dict] = field(default_factory=list)
    field_counts: dict = field(
        default_factory=lambda: {f: Counter() for f in ("recognizable", "category_agreement", *GRADED_FIELDS)}
    )
    unavailable: list[str] = field(default_factory=list)


# ----------------------------------------------------------------------------------------- input


def read_annotations(path: str | Path) -> pa.Table:
    """annotations.parquet, checked for the columns this stage needs (DataError names the file)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, None, "annotations table not found (run the `filter` stage first)")
    table = pq.read_table(path)
    missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
    if missing:
        raise DataError(path, None, f"missing columns {missing} (schema: docs/data_contracts.md)")
    if ROW in table.column_names or any(c in table.column_names for c in JUDGMENT_SCHEMA.names):
        raise DataError(path, None, "input already has judgment columns: pass annotations.parquet, not judged.parquet")
    return table


def shard_of(image_root: str, file_path: str, num_shards: int) -> int:
    """Stable shard of an image (crc32 of its path): all annotations of an image share a shard."""
    return zlib.crc32(f"{image_root}/{file_path}".encode()) % num_shards


def shard_rows(table: pa.Table, shard_index: int, num_shards: int) -> np.ndarray:
    """Row indices (int64, input order) of one shard."""
    if not 0 <= shard_index < num_shards:
        raise ValueError(f"shard_index {shard_index} not in [0, {num_shards})")
    roots, files = table.column("image_root").to_pylist(), table.column("file_path").to_pylist()
    return np.array(
        [i for i, (r, f) in enumerate(zip(roots, files)) if shard_of(r, f, num_shards) == shard_index], dtype=np.int64
    )


def needed_columns(table: pa.Table) -> dict[str, list]:
    """The columns this stage reads, as Python lists (the others pass through untouched)."""
    names = [c for c in (*REQUIRED_COLUMNS, *META_COLUMNS, "source_file") if c in table.column_names]
    return {c: table.column(c).to_pylist() for c in names}


def record_name(cols: dict, i: int) -> str:
    src = cols["source_file"][i] if "source_file" in cols else cols["file_path"][i]
    return f"{src}: ann_id {cols['ann_id'][i]}"


def crop_box(cols: dict, i: int) -> tuple[list[float], str] | None:
    """The 2D box the crop centres on: bbox2D_tight, else bbox2D_proj (paper); None if neither is set."""
    for key, name in (("bbox2D_tight", "tight"), ("bbox2D_proj", "proj")):
        box = cols[key][i]
        if is_set_box(box):
            return [float(v) for v in box], name
    return None


def read_rgb(path: Path) -> np.ndarray | None:
    """RGB uint8 (H, W, 3), or None when the file is missing or cannot be decoded."""
    if not path.is_file():
        return None
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    return None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def image_path(cols: dict, i: int, base: Path) -> Path:
    root = Path(cols["image_root"][i])
    return (root if root.is_absolute() else base / root) / cols["file_path"][i]


def make_request(cols: dict, i: int, image: np.ndarray, box: list[float]) -> JudgeRequest:
    """The crop (1.5x margin, 336 px) around `box`, with the box drawn in red for the judge."""
    tf = CropTransform.around_box(box, margin=CROP_MARGIN, size=CROP_SIZE)
    clean = crop_image(image, tf)  # (336, 336, 3)
    meta = {k: cols[k][i] for k in META_COLUMNS if k in cols}
    proj = cols["bbox2D_proj"][i]
    meta["bbox2D_proj"] = [float(v) for v in proj] if is_set_box(proj) else None
    return JudgeRequest(
        int(cols["ann_id"][i]),
        str(cols["category_name"][i]),
        draw_box2d(clean, tf, box),
        clean,
        tf,
        tuple(box),
        (image.shape[1], image.shape[0]),
        meta,
        source_patch(image, box),
    )


def source_patch(image: np.ndarray, box: Sequence[float], max_side: int = CROP_SIZE) -> np.ndarray | None:
    """The box region at the image's own resolution, shrunk (never enlarged) to max_side: image
    statistics such as blur must not measure the crop's resampling."""
    h, w = image.shape[:2]
    x1, y1 = max(int(np.floor(box[0])), 0), max(int(np.floor(box[1])), 0)
    x2, y2 = min(int(np.ceil(box[2])), w), min(int(np.ceil(box[3])), h)
    if x2 - x1 < 2 or y2 - y1 < 2:
        return None
    patch = image[y1:y2, x1:x2]
    f = max_side / max(patch.shape[:2])
    if f < 1:
        patch = cv2.resize(
            patch,
            (max(int(round(patch.shape[1] * f)), 1), max(int(round(patch.shape[0] * f)), 1)),
            interpolation=cv2.INTER_AREA,
        )
    return np.ascontiguousarray(patch)


def iter_chunks(
    cols: dict, rows: Sequence[int], chunk_size: int, base: Path
) -> Iterator[tuple[list[tuple[int, JudgeRequest, str]], list[tuple[int, str]]]]:
    """Chunks of (row, request, box source) grouped by image (each image read once), plus the rows
    that cannot become a request (row, reason)."""
    by_image: dict[Path, list[int]] = {}
    for i in rows:
        by_image.setdefault(image_path(cols, int(i), base), []).append(int(i))
    chunk: list[tuple[int, JudgeRequest, str]] = []
    bad: list[tuple[int, str]] = []
    for path, idx in by_image.items():
        image = read_rgb(path)
        for i in idx:
            cb = crop_box(cols, i)
            if image is None:
                bad.append((i, f"image unreadable: {path}"))
            elif cb is None:
                bad.append((i, "no 2D box: bbox2D_tight and bbox2D_proj are both unset"))
            else:
                chunk.append((i, make_request(cols, i, image, cb[0]), cb[1]))
        if len(chunk) >= chunk_size:
            yield chunk, bad
            chunk, bad = [], []
    if chunk or bad:
        yield chunk, bad


# ------------------------------------------------------------------------------------- judging


def judge_rows(
    table: pa.Table,
    rows: Sequence[int],
    judge: Judge,
    chunk_size: int = 64,
    base: str | Path = ".",
    progress: bool = True,
) -> ShardResult:
    """Judge the given rows; kept / rejected tables carry `_row`. Raises JudgeUnavailable (after
    judging and caching everything reachable) when some rows got no answer."""
    cols = needed_columns(table)
    acc, stand_in = _Acc(), bool(judge.describe().get("stand_in", False))
    bar = tqdm(total=len(rows), desc=f"semantic_filter [{judge.backend}]", unit="ann", disable=not progress)
    for chunk, bad in iter_chunks(cols, rows, chunk_size, Path(base)):
        for i, reason in bad:
            acc.rejects.append(reject_row(cols, i, reason))
        outcomes = judge.judge([req for _, req, _ in chunk]) if chunk else []
        for (i, req, source), out in zip(chunk, outcomes):
            collect(acc, cols, i, req, source, out, judge, stand_in)
        bar.update(len(chunk) + len(bad))
        n_unavail = sum(o.status == "unavailable" for o in outcomes)
        if chunk and n_unavail >= UNAVAILABLE_ABORT * len(chunk):
            break
    bar.close()
    if acc.unavailable:
        raise JudgeUnavailable(
            f"{len(acc.unavailable)} request(s) got no answer from {judge.backend} "
            f"({judge.model}); first: {acc.unavailable[0]}. Answers so far are cached: rerun."
        )
    result = ShardResult(kept_table(table, acc), rejects_table(acc.rejects), shard_stats(acc, len(rows), judge))
    check_counts(len(rows), result)
    return result


def collect(
    acc: _Acc, cols: dict, i: int, req: JudgeRequest, source: str, out: JudgeOutcome, judge: Judge, stand_in: bool
) -> None:
    """File one outcome under kept, rejected or unavailable."""
    if out.status == "unavailable":
        acc.unavailable.append(f"ann_id {req.ann_id}: {out.error}")
        return
    if out.status != "ok" or out.judgment is None:
        acc.rejects.append(reject_row(cols, i, out.error or "judge gave no judgment"))
        return
    j = out.judgment
    for name, counter in acc.field_counts.items():
        counter[str(getattr(j, name)).lower()] += 1
    keep, reason = keep_decision(j, req.claimed_category)
    if not keep:
        acc.rejects.append(reject_row(cols, i, reason))
        return
    acc.kept_rows.append(i)
    acc.kept_cols.append(
        {
            "judge_backend": judge.backend,
            "judge_model": judge.model,
            "judge_stand_in": stand_in,
            "judge_prompt_hash": prompt_hash(),
            "judge_box_source": source,
            **{k: getattr(j, k) for k in ("recognizable", "predicted_category", "category_agreement", *GRADED_FIELDS)},
            "judge_rationale": j.rationale,
            "keep_reason": reason,
        }
    )


def reject_row(cols: dict, i: int, reason: str) -> dict:
    return {
        "stage": STAGE,
        "ann_id": int(cols["ann_id"][i]),
        "sample_id": "",
        "record": record_name(cols, i),
        "reason": reason,
        ROW: int(i),
        "dataset": str(cols["dataset"][i]),
    }


def reason_key(reason: str) -> str:
    """The field a reject reason names: recognizable, occlusion, ..., malformed_answer, image_unreadable, no_2d_box."""
    head = reason.split("=", 1)[0]
    if head in ("recognizable", "category_agreement", *GRADED_FIELDS):
        return head
    if reason.startswith("judge answer malformed") or reason.startswith("judge gave"):
        return "malformed_answer"
    return "image_unreadable" if reason.startswith("image unreadable") else "no_2d_box"


def kept_table(table: pa.Table, acc: _Acc) -> pa.Table:
    """Input rows that were kept, input columns first, then the judgment columns and _row."""
    kept = table.take(pa.array(acc.kept_rows, type=pa.int64()))
    for f in JUDGMENT_SCHEMA:
        kept = kept.append_column(f, pa.array([c[f.name] for c in acc.kept_cols], type=f.type))
    return kept.append_column(ROW, pa.array(acc.kept_rows, type=pa.int64()))


def rejects_table(rows: list[dict]) -> pa.Table:
    schema = REJECT_SCHEMA.append(pa.field(ROW, pa.int64())).append(pa.field("dataset", pa.string()))
    return pa.Table.from_pylist(rows, schema=schema)


def shard_stats(acc: _Acc, n_in: int, judge: Judge) -> dict:
    cache = {"hits": getattr(judge, "hits", 0), "misses": getattr(judge, "misses", 0)}
    return {
        "records_in": n_in,
        "kept": len(acc.kept_rows),
        "rejected": len(acc.rejects),
        "field_counts": {k: dict(sorted(v.items())) for k, v in acc.field_counts.items()},
        "cache": cache,
    }


def check_counts(n_in: int, result: ShardResult) -> None:
    """Records in = kept + rejected, each exactly once (a violation is a bug here, never data)."""
    rows = result.kept.column(ROW).to_pylist() + result.rejects.column(ROW).to_pylist()
    if len(rows) != n_in or len(set(rows)) != n_in:
        raise RuntimeError(
            f"semantic_filter lost or duplicated records: {n_in} in, {result.kept.num_rows} kept + "
            f"{result.rejects.num_rows} rejected ({len(set(rows))} distinct)"
        )


# ------------------------------------------------------------------------------------- outputs


def retention(
    table_in: pa.Table, kept: pa.Table, rejects: pa.Table, judge_desc: dict, geometric: dict | None = None
) -> dict:
    """Per-dataset after-geometric -> after-semantic counts (paper Tab. "Per-dataset retention",
    last two columns), rejects by field; raw counts too when the filter's retention is given."""
    n_in = Counter(table_in.column("dataset").to_pylist())
    n_kept = Counter(kept.column("dataset").to_pylist())
    by_field: dict[str, Counter] = {}
    for ds, reason in zip(rejects.column("dataset").to_pylist(), rejects.column("reason").to_pylist()):
        by_field.setdefault(ds, Counter())[reason_key(reason)] += 1
    raw = {r["dataset"]: r["raw"] for r in (geometric or {}).get("datasets", [])}
    rows = [retention_row(ds, n_in[ds], n_kept[ds], by_field.get(ds, Counter()), raw.get(ds)) for ds in sorted(n_in)]
    total_fields = sum((by_field.get(ds, Counter()) for ds in n_in), Counter())
    total_raw = sum(raw.get(ds, 0) for ds in n_in) if raw else None
    total = retention_row("Total", sum(n_in.values()), sum(n_kept.values()), total_fields, total_raw)
    return {
        "stage": STAGE,
        "judge_backend": judge_desc.get("backend"),
        "judge_model": judge_desc.get("model"),
        "stand_in": bool(judge_desc.get("stand_in", False)),
        "prompt_hash": prompt_hash(),
        "datasets": rows,
        "total": total,
    }


def retention_row(name: str, n_geo: int, n_sem: int, fields: Counter, raw: int | None) -> dict:
    row = {
        "dataset": name,
        "after_geometric": n_geo,
        "after_semantic": n_sem,
        "pct": round(100.0 * n_sem / n_geo, 1) if n_geo else 0.0,
        "rejected_by_field": dict(sorted(fields.items())),
    }
    if raw is not None:
        row = {
            "dataset": name,
            "raw": raw,
            "pct_geometric": round(100.0 * n_geo / raw, 1) if raw else 0.0,
            **{k: v for k, v in row.items() if k != "dataset"},
        }
    return row


def retention_markdown(ret: dict) -> str:
    """The paper's table layout (raw columns only when the filter's retention was given)."""
    has_raw = "raw" in ret["total"]
    head = (
        "| Dataset | Anns (raw) | After geom. | % | After VLM | % |"
        if has_raw
        else "| Dataset | After geom. | After VLM | % |"
    )
    lines = [
        f"Judge: {ret['judge_backend']} ({ret['judge_model']})" + (" - STAND-IN, not a VLM" if ret["stand_in"] else ""),
        "",
        head,
        "|---" + "|---:" * (5 if has_raw else 3) + "|",
    ]
    for r in ret["datasets"] + [ret["total"]]:
        mid = (
            f"{r['raw']:,} | {r['after_geometric']:,} | {r['pct_geometric']:.1f}"
            if has_raw
            else f"{r['after_geometric']:,}"
        )
        lines.append(f"| {r['dataset']} | {mid} | {r['after_semantic']:,} | {r['pct']:.1f} |")
    return "\n".join(lines) + "\n"


def run_description(
    cfg: SemanticFilterConfig, judge_desc: dict, annotations: Path, base: Path, counts: dict, cache: dict
) -> dict:
    """Everything needed to say how this output was made (no secret: the key env var's name only)."""
    return {
        "stage": STAGE,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "git": git_revision(base),
        "params": asdict(cfg),
        "judge": judge_desc,
        "prompt": {**prompt_spec(), "hash": prompt_hash()},
        "crop": {"size": CROP_SIZE, "margin": CROP_MARGIN, "box": "bbox2D_tight, else bbox2D_proj; drawn in red"},
        "inputs": {"annotations": str(annotations)},
        "counts": counts,
        "cache": cache,
    }


def contact_sheet(
    table_in: pa.Table, kept: pa.Table, rejects: pa.Table, n: int, base: Path, cols_per_row: int = 4
) -> np.ndarray:
    """RGB sheet of judged crops (red box as the judge saw it), half kept and half rejected, each
    captioned with ann_id, category and verdict; deterministic (lowest input rows first)."""
    picks = example_rows(kept, rejects, n)
    cols = needed_columns(table_in)
    tiles = [caption_tile(example_crop(cols, i, base), lines) for i, lines in picks]
    if not tiles:
        tiles = [caption_tile(np.zeros((CROP_SIZE, CROP_SIZE, 3), np.uint8), ["no records"])]
    while len(tiles) % cols_per_row and len(tiles) > cols_per_row:
        tiles.append(np.full_like(tiles[0], 255))
    rows = [np.hstack(tiles[k : k + cols_per_row]) for k in range(0, len(tiles), cols_per_row)]
    return np.vstack(rows)


def example_rows(kept: pa.Table, rejects: pa.Table, n: int) -> list[tuple[int, list[str]]]:
    k_rows, r_rows = kept.column(ROW).to_pylist(), rejects.column(ROW).to_pylist()
    n_rej = min(len(r_rows), n // 2) if k_rows else min(len(r_rows), n)
    n_keep = min(len(k_rows), n - n_rej)
    k_idx = sorted(range(len(k_rows)), key=lambda j: k_rows[j])[:n_keep]
    r_idx = sorted(range(len(r_rows)), key=lambda j: r_rows[j])[:n_rej]
    q = kept.column("image_quality").to_pylist()
    k_ids, k_cat = kept.column("ann_id").to_pylist(), kept.column("category_name").to_pylist()
    occ = kept.column("occlusion").to_pylist()
    picks = [(k_rows[j], [f"KEEP  #{k_ids[j]} {k_cat[j]}", f"quality {q[j]}, occlusion {occ[j]}"]) for j in k_idx]
    r_ids, reasons = rejects.column("ann_id").to_pylist(), rejects.column("reason").to_pylist()
    return picks + [(r_rows[j], [f"REJECT  #{r_ids[j]}", reasons[j][:46]]) for j in r_idx]


def example_crop(cols: dict, i: int, base: Path) -> np.ndarray:
    image, cb = read_rgb(image_path(cols, i, base)), crop_box(cols, i)
    if image is None or cb is None:
        return np.zeros((CROP_SIZE, CROP_SIZE, 3), np.uint8)
    return make_request(cols, i, image, cb[0]).image


def caption_tile(crop: np.ndarray, lines: list[str], band: int = 44) -> np.ndarray:
    tile = np.full((crop.shape[0] + band, crop.shape[1], 3), 255, np.uint8)
    tile[: crop.shape[0]] = crop
    color = (0, 128, 0) if lines and lines[0].startswith("KEEP") else (200, 0, 0)
    for k, text in enumerate(lines[:2]):
        cv2.putText(tile, text, (6, crop.shape[0] + 18 + 20 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.5, color, 1, cv2.LINE_AA)
    cv2.rectangle(tile, (0, 0), (tile.shape[1] - 1, tile.shape[0] - 1), (255, 255, 255), 2)
    return tile


def write_png(rgb: np.ndarray, path: str | Path) -> Path:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError(f"PNG encoding failed for {path}")
    return atomic_write_bytes(path, buf.tobytes())


@dataclass(frozen=True)
class Outputs:
    """Where the stage writes (the DVC outs)."""

    judged: Path = Path("data/judged.parquet")
    rejects: Path = Path("data/rejects_semantic.parquet")
    metrics: Path = Path("metrics/retention_semantic.json")
    run: Path = Path("data/semantic_run.json")
    examples: Path = Path("plots/semantic_examples.png")


def write_outputs(
    cfg: SemanticFilterConfig,
    annotations: Path,
    table_in: pa.Table,
    parts: list[ShardResult],
    judge_desc: dict,
    out: Outputs,
    base: Path,
    geometric: dict | None = None,
) -> dict:
    """Merge shard results (input order), check counts, write all outputs atomically; returns counts."""
    kept = pa.concat_tables([p.kept for p in parts]).sort_by(ROW)
    rejects = pa.concat_tables([p.rejects for p in parts]).sort_by(ROW)
    check_counts(table_in.num_rows, ShardResult(kept, rejects))
    ret = retention(table_in, kept, rejects, judge_desc, geometric)
    cache = {k: sum(p.stats.get("cache", {}).get(k, 0) for p in parts) for k in ("hits", "misses")}
    counts = {
        "records_in": table_in.num_rows,
        "kept": kept.num_rows,
        "rejected": rejects.num_rows,
        "field_counts": merge_field_counts(parts),
    }
    sheet = contact_sheet(table_in, kept, rejects, cfg.examples, base)
    write_parquet(kept.drop_columns([ROW]), out.judged)
    write_parquet(rejects.drop_columns([ROW, "dataset"]), out.rejects)
    atomic_write_json(out.metrics, ret, indent=2)
    atomic_write_text(Path(out.metrics).with_suffix(".md"), retention_markdown(ret))
    atomic_write_json(out.run, run_description(cfg, judge_desc, annotations, base, counts, cache), indent=2)
    write_png(sheet, out.examples)
    return {
        **counts,
        "cache": cache,
        "retention": ret["total"],
        "judge_backend": ret["judge_backend"],
        "stand_in": ret["stand_in"],
    }


def merge_field_counts(parts: list[ShardResult]) -> dict:
    total: dict[str, Counter] = {}
    for p in parts:
        for name, counts in p.stats.get("field_counts", {}).items():
            total.setdefault(name, Counter()).update(counts)
    return {k: dict(sorted(v.items())) for k, v in total.items()}


def load_geometric(path: str | Path | None) -> dict | None:
    """The filter stage's retention JSON (for the raw column), when given and present."""
    if not path or not Path(path).is_file():
        return None
    return json.loads(Path(path).read_text())


# --------------------------------------------------------------------------------- entry points


def run_semantic_filter(
    cfg: SemanticFilterConfig,
    annotations: str | Path = "data/annotations.parquet",
    out: Outputs = Outputs(),
    base: str | Path = ".",
    geometric_retention: str | Path | None = None,
    judge: Judge | None = None,
    progress: bool = True,
) -> dict:
    """The DVC stage: judge every row of `annotations` and write all outputs; returns counts."""
    base, annotations = Path(base), Path(annotations)
    table = read_annotations(annotations)
    judge = judge or make_judge(cfg, base)
    try:
        part = judge_rows(table, np.arange(table.num_rows), judge, cfg.chunk_size, base, progress)
        desc = judge.describe()
    finally:
        judge.close()
    return write_outputs(cfg, annotations, table, [part], desc, out, base, load_geometric(geometric_retention))


def shard_paths(shard_dir: str | Path, shard_index: int) -> tuple[Path, Path, Path]:
    d = Path(shard_dir)
    return (
        d / f"kept-{shard_index:05d}.parquet",
        d / f"rejects-{shard_index:05d}.parquet",
        d / f"stats-{shard_index:05d}.json",
    )


def judge_shard(
    cfg: SemanticFilterConfig,
    annotations: str | Path,
    shard_index: int,
    num_shards: int,
    shard_dir: str | Path,
    base: str | Path = ".",
    progress: bool = False,
) -> dict:
    """One shard (images with crc32(path) % num_shards == shard_index): judge and write its kept /
    rejects / stats files under shard_dir (atomic). What a Prefect task calls; returns its stats."""
    base = Path(base)
    table = read_annotations(annotations)
    judge = make_judge(cfg, base)
    try:
        part = judge_rows(table, shard_rows(table, shard_index, num_shards), judge, cfg.chunk_size, base, progress)
        stats = {**part.stats, "shard_index": shard_index, "num_shards": num_shards, "judge": judge.describe()}
    finally:
        judge.close()
    kept_p, rej_p, stats_p = shard_paths(shard_dir, shard_index)
    write_parquet(part.kept, kept_p)
    write_parquet(part.rejects, rej_p)
    atomic_write_json(stats_p, stats, indent=2)
    return stats


def merge_shards(
    cfg: SemanticFilterConfig,
    annotations: str | Path,
    shard_dir: str | Path,
    num_shards: int,
    out: Outputs = Outputs(),
    base: str | Path = ".",
    geometric_retention: str | Path | None = None,
) -> dict:
    """Concatenate the shard files into the stage outputs (every shard must be present)."""
    table = read_annotations(annotations)
    parts, desc = [], {}
    for k in range(num_shards):
        kept_p, rej_p, stats_p = shard_paths(shard_dir, k)
        if not stats_p.is_file():
            raise FileNotFoundError(f"{stats_p}: shard {k} of {num_shards} has not finished")
        stats = json.loads(stats_p.read_text())
        desc = stats.pop("judge")
        parts.append(ShardResult(pq.read_table(kept_p), pq.read_table(rej_p), stats))
    return write_outputs(
        cfg, Path(annotations), table, parts, desc, out, Path(base), load_geometric(geometric_retention)
    )


__all__ = [
    "JUDGMENT_SCHEMA",
    "Outputs",
    "REJECT_SCHEMA",
    "ShardResult",
    "judge_rows",
    "judge_shard",
    "merge_shards",
    "read_annotations",
    "retention",
    "run_semantic_filter",
    "shard_rows",
]
