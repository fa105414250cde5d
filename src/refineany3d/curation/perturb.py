"""Stage `perturb`: the depth-perturbation training set (paper App. "Depth-Perturbation Training Set").

For each kept annotation: one crop (`CropTransform.around_box` on bbox2D_tight, else bbox2D_proj,
margin 1.5, 336 x 336), stored once as JPEG at `<crops>/<shard>/<ann_id>.jpg` and reused by all
9 samples, so only the wireframe differs between them (no shortcut from the crop region). Then
one sample per slot (`refineany3d.actions.SLOTS`): r uniform in the slot, dz = r * s_obj, and
the perturbed box is `box.shifted_depth(dz)`.

Convention: the paper's text says the corners move "along the camera-frame z axis"; this project
moves the box along its CAMERA RAY (DESIGN §3: centre scaled by d'/d, so the box stays on the
same pixels and only its depth changes). dz is the change of the centre's z either way; for a
box on the optical axis the two are identical. +dz = the box is too far, so the target is
<depth_closer>.

A draw whose perturbed cuboid has a corner behind the camera (z <= 0), or whose wireframe's
larger crop-pixel extent (`wireframe_extent`) is below `perturb.min_wireframe_px`, is re-drawn;
after `max_attempts` draws the sample becomes a reject with the reason. Annotations whose image
is missing or whose box / crop is invalid become rejects (sample_id empty). Each annotation's
RNG is seeded from (seed, ann_id), so the output does not depend on sharding or worker count.

Work is sharded: a shard is a fixed-size chunk of annotations in ann_id order. A shard writes
its crops, `_samples.parquet`, `_rejects.parquet` and finally `_manifest.json` (all atomic); a
rerun skips a shard whose manifest matches its inputs and config and whose files are all there,
so a killed run resumes by shard. `merge_shards` concatenates the parts into samples.parquet.
Samples are never rendered here unless `render_samples`: consumers re-render with `render_row`,
which calls the one shared `refineany3d.render.render_sample`.

    python -m stages.perturb --params params.yaml     (or flows.curation.perturb_flow for Prefect/Dask)
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..actions import ALL_ACTIONS, SLOTS, Slot, sample_ratio
from ..config import PerturbConfig
from ..errors import DataError, GeometryError
from ..geometry.box import Box3D
from ..geometry.camera import check_intrinsics
from ..io.atomic import atomic_write_bytes, atomic_write_json
from ..render import CropTransform, crop_image, render_sample, wireframe_extent
from .filter import REJECT_SCHEMA, fixed_list, is_set, rejects_table, write_parquet

STAGE = "perturb"
FORMAT_VERSION = 1
SAMPLES_PART, REJECTS_PART, MANIFEST = "_samples.parquet", "_rejects.parquet", "_manifest.json"
REQUIRED_COLUMNS = (
    "ann_id",
    "image_id",
    "dataset",
    "split",
    "image_root",
    "file_path",
    "K",
    "category_id",
    "category_name",
    "center_cam",
    "dimensions",
    "R_cam",
    "bbox2D_tight",
    "bbox2D_proj",
)
_SHARD_DIR = re.compile(r"^\d{5}$")

_F64_3 = pa.list_(pa.float64(), 3)
_F64_9 = pa.list_(pa.float64(), 9)
SAMPLE_SCHEMA = pa.schema(
    [
        ("sample_id", pa.string()),
        ("ann_id", pa.int64()),
        ("image_id", pa.int64()),
        ("slot", pa.int32()),
        ("r", pa.float64()),
        ("delta_z", pa.float64()),
        ("target_direction", pa.int32()),
        ("target_magnitude", pa.int32()),
        ("target_tokens", pa.string()),
        ("depth", pa.float64()),
        ("gt_depth", pa.float64()),
        ("s_obj", pa.float64()),
        ("center_cam", _F64_3),
        ("gt_center_cam", _F64_3),
        ("dimensions", _F64_3),
        ("R_cam", _F64_9),
        ("K", _F64_9),
        ("crop_path", pa.string()),
        ("crop_x0", pa.float64()),
        ("crop_y0", pa.float64()),
        ("crop_scale", pa.float64()),
        ("crop_size", pa.int32()),
        ("category_id", pa.int32()),
        ("category_name", pa.string()),
        ("dataset", pa.string()),
        ("split", pa.string()),
        ("shard", pa.int32()),
        ("attempts", pa.int32()),
        ("wireframe_w", pa.float64()),
        ("wireframe_h", pa.float64()),
        ("rendered_path", pa.string()),
    ]
)
_LIST_WIDTH = {"center_cam": 3, "gt_center_cam": 3, "dimensions": 3, "R_cam": 9, "K": 9}


@dataclass(frozen=True)
class SlotDraw:
    """An accepted draw for one slot: ratio, depth change, the perturbed box, tries and extent."""

    r: float
    delta_z: float
    box: Box3D
    attempts: int
    extent: tuple[float, float]


# ---------------------------------------------------------------- input and sharding


def read_input(path: str | Path) -> pa.Table:
    """The annotation columns perturb needs, sorted by ann_id; any table with the
    annotations.parquet columns works (annotations.parquet, judged.parquet)."""
    names = pq.read_schema(path).names
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if missing:
        raise DataError(path, None, f"missing columns {missing}: perturb needs the annotations.parquet columns")
    extra = [c for c in ("record",) if c in names]
    table = pq.read_table(path, columns=list(REQUIRED_COLUMNS) + extra).sort_by("ann_id")
    ids = table.column("ann_id").to_numpy()
    dup = ids[1:][ids[1:] == ids[:-1]]
    if len(dup):
        raise DataError(path, f"ann_id {int(dup[0])}", f"{len(dup)} duplicate ann_id values; ann_id must be unique")
    return table


def plan_shards(table: pa.Table, shard_size: int) -> list[pa.Table]:
    """Fixed-size chunks of the ann_id-sorted table; shard k holds rows [k*size, (k+1)*size)."""
    return [table.slice(i, shard_size) for i in range(0, table.num_rows, shard_size)]


def shard_name(index: int) -> str:
    return f"{index:05d}"


def annotation_rng(seed: int, ann_id: int) -> np.random.Generator:
    """The annotation's own RNG: seeded from (seed, ann_id) only."""
    return np.random.default_rng(np.random.SeedSequence([int(seed) % 2**64, int(ann_id) % 2**64]))


# ---------------------------------------------------------------- images and crops


def read_image_rgb(path: str | Path) -> np.ndarray:
    """RGB uint8 (H, W, 3); DataError when missing or unreadable."""
    if not Path(path).is_file():
        raise DataError(path, None, "image file not found")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DataError(path, None, "image file is not a readable image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def decode_jpeg(data: bytes) -> np.ndarray:
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def write_image_file(path: Path, data: bytes) -> None:
    """Temp file + rename (atomic against a killed process) without an fsync per image: the
    shard manifest, fsynced and written last, records every file's size, and a shard whose
    files do not match it (e.g. after a power loss) is recomputed."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def read_crop(crops_dir: str | Path, crop_path: str) -> np.ndarray:
    """The stored RGB crop of a sample (crop_path is relative to the crops folder)."""
    return read_image_rgb(Path(crops_dir) / crop_path)


def crop_box(row: dict) -> np.ndarray:
    """The 2D box the crop is centred on: bbox2D_tight when set, else bbox2D_proj."""
    tight, proj = (np.asarray(row[k], dtype=np.float64).reshape(1, 4) for k in ("bbox2D_tight", "bbox2D_proj"))
    for b in (tight, proj):
        if is_set(b)[0] and np.all(np.isfinite(b)):
            return b[0]
    raise GeometryError("neither bbox2D_tight nor bbox2D_proj is a set, finite 2D box")


def annotation_geometry(row: dict, cfg: PerturbConfig) -> tuple[Box3D, np.ndarray, CropTransform]:
    """GT box, K (3, 3) and crop transform of an annotation row; GeometryError/ValueError when invalid."""
    box = Box3D(row["center_cam"], row["dimensions"], row["R_cam"])
    K = np.asarray(row["K"], dtype=np.float64).reshape(3, 3)
    check_intrinsics(K, 1, 1)
    if box.depth <= 0:
        raise GeometryError(f"box centre is behind the camera (z = {box.depth:.3f})")
    return box, K, CropTransform.around_box(crop_box(row), cfg.crop_margin, cfg.crop_size)


# ---------------------------------------------------------------- drawing samples


def draw_slot(
    slot: Slot, box: Box3D, K: np.ndarray, transform: CropTransform, rng: np.random.Generator, cfg: PerturbConfig
) -> SlotDraw | str:
    """Draw r for a slot until the perturbed box is in front and not degenerate; else the reason.

    The ray move translates every corner by the same vector, whose z is dz, so the perturbed
    box's smallest corner z is the GT's plus dz (== Box3D.is_behind of the moved box, cheaper)."""
    why, r = "", 0.0
    gt_min_z = float(box.corners()[:, 2].min())
    for attempt in range(1, cfg.max_attempts + 1):
        r = sample_ratio(slot, rng)
        dz = r * box.s_obj
        if not box.depth + dz > 0:
            why = f"centre behind the camera (depth {box.depth + dz:.3f})"
            continue
        if gt_min_z + dz <= 0:
            why = f"a corner behind the camera (min z {gt_min_z + dz:.3f})"
            continue
        moved = box.shifted_depth(dz)
        w, h = wireframe_extent(transform, moved, K)
        if max(w, h) < cfg.min_wireframe_px:
            why = f"degenerate wireframe {max(w, h):.1f} px < {cfg.min_wireframe_px:g} px"
            continue
        return SlotDraw(r, dz, moved, attempt, (w, h))
    return f"slot {slot.index}: {cfg.max_attempts} draws rejected, last: {why} (r={r:+.3f})"


def sample_record(
    row: dict,
    slot: Slot,
    draw: SlotDraw,
    box: Box3D,
    K: np.ndarray,
    transform: CropTransform,
    crop_path: str,
    shard: int,
) -> dict:
    """One samples.parquet row: targets, perturbed + GT geometry, and what re-rendering needs."""
    action = slot.action
    return {
        "sample_id": f"{row['ann_id']}_{slot.index}",
        "ann_id": int(row["ann_id"]),
        "image_id": int(row["image_id"]),
        "slot": slot.index,
        "r": draw.r,
        "delta_z": draw.delta_z,
        "target_direction": int(action.direction),
        "target_magnitude": int(action.magnitude),
        "target_tokens": action.tokens,
        "depth": draw.box.depth,
        "gt_depth": box.depth,
        "s_obj": box.s_obj,
        "center_cam": draw.box.center,
        "gt_center_cam": box.center,
        "dimensions": box.dims,
        "R_cam": box.R.reshape(9),
        "K": K.reshape(9),
        "crop_path": crop_path,
        **transform.to_dict(),
        "category_id": int(row["category_id"]),
        "category_name": row["category_name"],
        "dataset": row["dataset"],
        "split": row["split"],
        "shard": shard,
        "attempts": draw.attempts,
        "wireframe_w": draw.extent[0],
        "wireframe_h": draw.extent[1],
        "rendered_path": "",
    }


def _reject(ann_id: int, sample_id: str, record: str, reason: str) -> dict:
    return {"stage": STAGE, "ann_id": int(ann_id), "sample_id": sample_id, "record": record, "reason": reason}


def perturb_annotation(
    row: dict, image: np.ndarray, shard_dir: Path, shard: int, cfg: PerturbConfig
) -> tuple[list[dict], list[dict]]:
    """The 9 samples (and rejects) of one annotation; writes its crop (and rendered samples)."""
    ann_id = int(row["ann_id"])
    record = str(row.get("record") or f"ann_id {ann_id}")
    try:
        box, K, transform = annotation_geometry(row, cfg)
    except (GeometryError, ValueError, TypeError) as e:
        return [], [_reject(ann_id, "", record, f"invalid annotation: {e}")]
    rng = annotation_rng(cfg.seed, ann_id)
    draws = [(slot, draw_slot(slot, box, K, transform, rng, cfg)) for slot in SLOTS]
    rejects = [_reject(ann_id, f"{ann_id}_{s.index}", f"{ann_id}_{s.index}", d) for s, d in draws if isinstance(d, str)]
    kept = [(s, d) for s, d in draws if not isinstance(d, str)]
    if not kept:
        return [], rejects
    crop_rel = f"{shard_name(shard)}/{ann_id}.jpg"
    jpeg = encode_jpeg(crop_image(image, transform), cfg.jpeg_quality)
    write_image_file(shard_dir / f"{ann_id}.jpg", jpeg)
    samples = [sample_record(row, s, d, box, K, transform, crop_rel, shard) for s, d in kept]
    if cfg.render_samples:
        write_rendered(samples, decode_jpeg(jpeg), [d for _, d in kept], transform, K, shard_dir, cfg)
    return samples, rejects


def write_rendered(
    samples: list[dict],
    crop: np.ndarray,
    draws: list[SlotDraw],
    transform: CropTransform,
    K: np.ndarray,
    shard_dir: Path,
    cfg: PerturbConfig,
) -> None:
    """Store each sample's picture (the decoded crop + its wireframe) next to the crop."""
    for rec, draw in zip(samples, draws):
        name = f"{rec['sample_id']}.jpg"
        write_image_file(shard_dir / name, encode_jpeg(render_sample(crop, transform, draw.box, K), cfg.jpeg_quality))
        rec["rendered_path"] = f"{shard_dir.name}/{name}"


# ---------------------------------------------------------------- shards


def output_config(cfg: PerturbConfig) -> dict:
    """The config fields that change a shard's output (shard_size/workers/contact sheet do not)."""
    keep = ("seed", "crop_size", "crop_margin", "jpeg_quality", "min_wireframe_px", "max_attempts", "render_samples")
    return {"format_version": FORMAT_VERSION, **{k: v for k, v in asdict(cfg).items() if k in keep}}


def shard_fingerprint(table: pa.Table, cfg: PerturbConfig) -> str:
    """sha256 of the shard's input rows and the output config (image files are assumed immutable)."""
    h = hashlib.sha256(json.dumps(output_config(cfg), sort_keys=True).encode())
    sink = pa.BufferOutputStream()
    t = table.combine_chunks().replace_schema_metadata(None)
    with pa.ipc.new_stream(sink, t.schema) as writer:
        writer.write_table(t)
    h.update(sink.getvalue().to_pybytes())
    return h.hexdigest()


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def shard_is_done(shard_dir: Path, fingerprint: str) -> bool:
    """True when the manifest matches and every file it lists is there with the recorded content."""
    try:
        manifest = json.loads((shard_dir / MANIFEST).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return False
    if manifest.get("fingerprint") != fingerprint:
        return False
    for name, digest in manifest.get("parts", {}).items():
        if not (shard_dir / name).is_file() or _sha256(shard_dir / name) != digest:
            return False
    return all(_size(shard_dir / name) == size for name, size in manifest.get("files", {}).items())


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return -1


def reset_shard_dir(shard_dir: Path) -> int:
    """Empty an unfinished shard's folder (crops, parts and temp files a killed run left behind),
    so a recomputed shard holds exactly its own files; returns how many stale temp files it had."""
    stale = len(list(shard_dir.glob(".*.tmp"))) if shard_dir.is_dir() else 0
    if shard_dir.is_dir():
        shutil.rmtree(shard_dir)
    shard_dir.mkdir(parents=True)
    return stale


def _rows_by_image(rows: list[dict]) -> dict[tuple[str, str], list[dict]]:
    groups: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        groups.setdefault((str(row["image_root"]), str(row["file_path"])), []).append(row)
    return groups


def samples_table(records: list[dict]) -> pa.Table:
    """samples.parquet rows -> Arrow table (SAMPLE_SCHEMA)."""
    arrays = []
    for f in SAMPLE_SCHEMA:
        values = [r[f.name] for r in records]
        if f.name in _LIST_WIDTH:
            w = _LIST_WIDTH[f.name]
            arrays.append(fixed_list(np.asarray(values, dtype=np.float64).reshape(-1, w), w))
        else:
            arrays.append(pa.array(values, type=f.type))
    return pa.Table.from_arrays(arrays, schema=SAMPLE_SCHEMA)


def perturb_shard(table: pa.Table, shard: int, crops_dir: str | Path, cfg: PerturbConfig) -> dict:
    """Produce (or, when already done, skip) one shard; returns a small summary."""
    shard_dir = Path(crops_dir) / shard_name(shard)
    fingerprint = shard_fingerprint(table, cfg)
    if shard_is_done(shard_dir, fingerprint):
        manifest = json.loads((shard_dir / MANIFEST).read_text())
        return {"shard": shard, "skipped": True, **manifest["counts"]}
    stale = reset_shard_dir(shard_dir)
    samples, rejects = [], []
    for (root, fp), rows in _rows_by_image(table.to_pylist()).items():
        try:
            image = read_image_rgb(Path(root) / fp)
        except DataError as e:
            rejects += [
                _reject(r["ann_id"], "", str(r.get("record") or f"ann_id {r['ann_id']}"), e.reason + f": {e.path}")
                for r in rows
            ]
            continue
        for row in rows:
            s, r = perturb_annotation(row, image, shard_dir, shard, cfg)
            samples += s
            rejects += r
    samples.sort(key=lambda r: (r["ann_id"], r["slot"]))
    rejects.sort(key=lambda r: (r["ann_id"], r["sample_id"]))
    return write_shard(shard_dir, shard, fingerprint, samples, rejects, table.num_rows, stale)


def write_shard(
    shard_dir: Path, shard: int, fingerprint: str, samples: list[dict], rejects: list[dict], n_in: int, stale: int
) -> dict:
    """Parts first, manifest last: a shard without a manifest is not done."""
    write_parquet(samples_table(samples), shard_dir / SAMPLES_PART)
    write_parquet(rejects_table(rejects), shard_dir / REJECTS_PART)
    names = sorted(
        {r["crop_path"].split("/", 1)[1] for r in samples}
        | {r["rendered_path"].split("/", 1)[1] for r in samples if r["rendered_path"]}
    )
    files = {name: _size(shard_dir / name) for name in names}
    counts = {"annotations": n_in, "samples": len(samples), "rejects": len(rejects)}
    manifest = {
        "shard": shard,
        "fingerprint": fingerprint,
        "counts": counts,
        "files": files,
        "parts": {n: _sha256(shard_dir / n) for n in (SAMPLES_PART, REJECTS_PART)},
    }
    atomic_write_json(shard_dir / MANIFEST, manifest, indent=1)
    return {"shard": shard, "skipped": False, "stale_temps_removed": stale, **counts}


# ---------------------------------------------------------------- merge, metrics, contact sheet


def merge_shards(
    n_shards: int, crops_dir: str | Path, samples_out: str | Path, rejects_out: str | Path
) -> tuple[pa.Table, pa.Table]:
    """Concatenate the shard parts (in shard order) into samples.parquet and the perturb rejects;
    removes shard folders a previous, larger run left behind."""
    crops_dir = Path(crops_dir)
    samples, rejects = [], []
    for k in range(n_shards):
        d = crops_dir / shard_name(k)
        if not (d / MANIFEST).is_file():
            raise RuntimeError(f"perturb shard {k} is not finished ({d / MANIFEST} missing); rerun the stage")
        samples.append(pq.read_table(d / SAMPLES_PART, schema=SAMPLE_SCHEMA))
        rejects.append(pq.read_table(d / REJECTS_PART, schema=REJECT_SCHEMA))
    remove_extra_shards(crops_dir, n_shards)
    s = pa.concat_tables(samples) if samples else SAMPLE_SCHEMA.empty_table()
    r = pa.concat_tables(rejects) if rejects else REJECT_SCHEMA.empty_table()
    write_parquet(s, samples_out)
    write_parquet(r, rejects_out)
    return s, r


def remove_extra_shards(crops_dir: Path, n_shards: int) -> None:
    for d in crops_dir.iterdir() if crops_dir.is_dir() else []:
        if d.is_dir() and _SHARD_DIR.match(d.name) and int(d.name) >= n_shards:
            shutil.rmtree(d)


def _reason_key(reason: str) -> str:
    for key in ("behind the camera", "degenerate", "image file", "invalid annotation"):
        if key in reason:
            return key.replace(" ", "_")
    return "other"


def perturb_distribution(samples: pa.Table, rejects: pa.Table, n_annotations: int) -> dict:
    """Action-token counts and shares vs. the schedule's (6 pairs x 1/9, ok 3/9), and rejects."""
    tokens = samples.column("target_tokens").to_pylist()
    slots = samples.column("slot").to_numpy()
    attempts = samples.column("attempts").to_numpy()
    n = len(tokens)
    dist = {}
    for a in ALL_ACTIONS:
        c = tokens.count(a.tokens)
        dist[a.tokens] = {
            "count": c,
            "share": round(c / n, 6) if n else 0.0,
            "expected_share": round((3 if a.index == 6 else 1) / 9, 6),
        }
    reasons = rejects.column("reason").to_pylist()
    sample_rej = [s for s in rejects.column("sample_id").to_pylist() if s]
    return {
        "stage": STAGE,
        "n_annotations_in": n_annotations,
        "n_annotations_with_samples": len(set(samples.column("ann_id").to_pylist())),
        "n_samples": n,
        "n_sample_rejects": len(sample_rej),
        "n_annotation_rejects": len(reasons) - len(sample_rej),
        "tokens": dist,
        "slots": {str(k): int(np.sum(slots == k)) for k in range(len(SLOTS))},
        "resampled_samples": int(np.sum(attempts > 1)),
        "max_attempts_used": int(attempts.max()) if n else 0,
        "reject_reasons": {
            k: sum(1 for r in reasons if _reason_key(r) == k) for k in sorted({_reason_key(r) for r in reasons})
        },
    }


def sample_box(row: dict) -> Box3D:
    """The (perturbed) box of a samples.parquet row."""
    return Box3D(row["center_cam"], row["dimensions"], row["R_cam"])


def sample_transform(row: dict) -> CropTransform:
    return CropTransform.from_dict(row)


def render_row(row: dict, crops_dir: str | Path, crop: np.ndarray | None = None) -> np.ndarray:
    """A sample's picture, re-rendered from its stored crop with the shared render_sample."""
    crop = read_crop(crops_dir, row["crop_path"]) if crop is None else crop
    return render_sample(crop, sample_transform(row), sample_box(row), np.asarray(row["K"]).reshape(3, 3))


def _label(tile: np.ndarray, lines: Iterable[str]) -> None:
    for k, text in enumerate(lines):
        y = 16 + 16 * k
        (w, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.42, 1)
        cv2.rectangle(tile, (0, y - 13), (w + 6, y + 4), (0, 0, 0), -1)
        cv2.putText(tile, text, (3, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)


def contact_sheet(samples: pa.Table, crops_dir: str | Path, n_objects: int, tile: int = 224) -> np.ndarray:
    """RGB picture: one row per object (the first with all 9 samples), one labelled tile per slot."""
    by_ann: dict[int, list[dict]] = {}
    for row in samples.to_pylist():
        by_ann.setdefault(row["ann_id"], []).append(row)
    complete = [rows for rows in by_ann.values() if len(rows) == len(SLOTS)][:n_objects]
    if not complete:
        sheet = np.zeros((tile, tile * 3, 3), np.uint8)
        _label(sheet, ["no object with all 9 samples"])
        return sheet
    grid = []
    for rows in complete:
        crop = read_crop(crops_dir, rows[0]["crop_path"])
        tiles = []
        for row in sorted(rows, key=lambda r: r["slot"]):
            t = cv2.resize(render_row(row, crops_dir, crop), (tile, tile), interpolation=cv2.INTER_AREA)
            short = row["target_tokens"].replace("<depth_", "").replace("><step_", "/").strip("<>")
            _label(
                t,
                [f"slot {row['slot']}: {short}", f"r={row['r']:+.2f}"]
                + ([f"{row['category_name']} #{row['ann_id']}"] if row["slot"] == 0 else []),
            )
            tiles.append(t)
        grid.append(np.concatenate(tiles, axis=1))
    return np.concatenate(grid, axis=0)


def write_contact_sheet(samples: pa.Table, crops_dir: str | Path, path: str | Path, n_objects: int) -> Path:
    sheet = contact_sheet(samples, crops_dir, n_objects)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return atomic_write_bytes(path, buf.tobytes())


def finish(
    n_annotations: int,
    n_shards: int,
    crops_dir: str | Path,
    samples_out: str | Path,
    rejects_out: str | Path,
    metrics_out: str | Path,
    plot_out: str | Path | None,
    cfg: PerturbConfig,
) -> dict:
    """Merge the shards, write the distribution metrics and the contact sheet; returns the metrics."""
    samples, rejects = merge_shards(n_shards, crops_dir, samples_out, rejects_out)
    metrics = perturb_distribution(samples, rejects, n_annotations)
    metrics["n_shards"] = n_shards
    atomic_write_json(metrics_out, metrics, indent=2)
    if plot_out is not None and cfg.contact_sheet_objects > 0:
        write_contact_sheet(samples, crops_dir, plot_out, cfg.contact_sheet_objects)
    return metrics


# ---------------------------------------------------------------- the stage (no Prefect)


def _init_worker() -> None:
    cv2.setNumThreads(1)


def run_shards(shards: list[pa.Table], crops_dir: str | Path, cfg: PerturbConfig, progress: bool = True) -> list[dict]:
    """All shards, in this process (workers = 1) or a process pool of cfg.workers."""
    from tqdm import tqdm

    bar = tqdm(total=len(shards), desc="perturb: shards", unit="shard", disable=not progress)
    out: list[dict] = []
    if cfg.workers == 1 or len(shards) <= 1:
        for k, t in enumerate(shards):
            out.append(perturb_shard(t, k, crops_dir, cfg))
            bar.update()
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(cfg.workers, mp_context=mp.get_context("spawn"), initializer=_init_worker) as pool:
            futures = [pool.submit(perturb_shard, t, k, crops_dir, cfg) for k, t in enumerate(shards)]
            for f in as_completed(futures):
                out.append(f.result())
                bar.update()
    bar.close()
    return sorted(out, key=lambda s: s["shard"])


def run_perturb(
    input_path: str | Path,
    crops_dir: str | Path,
    samples_out: str | Path,
    rejects_out: str | Path,
    metrics_out: str | Path,
    plot_out: str | Path | None,
    cfg: PerturbConfig,
    progress: bool = True,
) -> dict[str, Any]:
    """The DVC stage: read annotations, perturb every shard (resuming finished ones), merge."""
    table = read_input(input_path)
    shards = plan_shards(table, cfg.shard_size)
    summaries = run_shards(shards, crops_dir, cfg, progress)
    metrics = finish(table.num_rows, len(shards), crops_dir, samples_out, rejects_out, metrics_out, plot_out, cfg)
    metrics["shards_skipped"] = sum(1 for s in summaries if s["skipped"])
    return metrics


__all__ = [
    "REQUIRED_COLUMNS",
    "SAMPLE_SCHEMA",
    "SlotDraw",
    "annotation_rng",
    "contact_sheet",
    "draw_slot",
    "finish",
    "merge_shards",
    "perturb_annotation",
    "perturb_distribution",
    "perturb_shard",
    "plan_shards",
    "read_crop",
    "read_input",
    "render_row",
    "run_perturb",
    "run_shards",
    "sample_box",
    "sample_transform",
    "shard_fingerprint",
    "shard_is_done",
    "write_contact_sheet",
]
