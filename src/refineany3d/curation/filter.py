"""Stage `filter`: flatten Omni3D dataset JSONs into `annotations.parquet`, keeping only the
annotations that pass the paper's geometric and metadata filter (App. "Annotation Filtering").

An annotation is kept when it is a valid 3D box in front of the camera, its 2D footprint is at
least 32 x 32 px, truncation <= 0.05, visibility >= 0.8 (>= 0.6 for nuScenes), IoU(bbox2D_tight,
bbox2D_proj) > 0.85 when both are set, and the geometric truncation 1 - area(bbox2D_trunc) /
area(bbox2D_proj) <= 0.05. Every other record lands in `rejects.parquet` with its FIRST failing
rule (rules run in the order of RULES below); that includes the records the JSON reader refuses
(`load_omni3d(..., on_error="skip")`: reason = the reader's), so records in = kept + rejected.

Choices (documented in docs/data_contracts.md):
* The 2D footprint is bbox2D_tight when set, else bbox2D_trunc, else bbox2D_proj (Omni3D's own
  order in cubercnn's `is_ignore`); which one was used is the `footprint_source` column.
* truncation / visibility < 0 mean "unknown" in Omni3D and pass their rule (cubercnn's
  convention; `filter.unknown_passes`); NaN never passes.
* "In front of the camera": the behind_camera flag is false and every corner has z > 0.
* Geometric truncation needs bbox2D_proj; with proj set and trunc unset, nothing is in view (1.0).
* Computed ratios are compared with EPS slack, so a value on a threshold up to float rounding
  counts as on it (truncation 0.05 passes, IoU 0.85 fails).

The rules are vectorised over numpy columns (flattening the JSON dicts is the only per-record
Python work). Run as the DVC stage `python -m stages.filter`, or call `run_filter`.
"""

from __future__ import annotations

import gc
import glob
import itertools
import re
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from ..config import FilterConfig
from ..errors import DataError
from ..io.atomic import atomic_write_json, atomic_write_text
from ..io.omni3d import Omni3DDataset, load_omni3d
from ..io.tables import write_parquet

EPS = 1e-9
UNSET = -1.0
STAGE = "filter"

_F64_3 = pa.list_(pa.float64(), 3)
_F64_4 = pa.list_(pa.float64(), 4)
_F64_9 = pa.list_(pa.float64(), 9)

ANNOTATION_SCHEMA = pa.schema(
    [
        ("ann_id", pa.int64()),
        ("image_id", pa.int64()),
        ("dataset", pa.string()),
        ("split", pa.string()),
        ("source_file", pa.string()),
        ("image_root", pa.string()),
        ("file_path", pa.string()),
        ("width", pa.int32()),
        ("height", pa.int32()),
        ("K", _F64_9),
        ("category_id", pa.int32()),
        ("category_name", pa.string()),
        ("center_cam", _F64_3),
        ("dimensions", _F64_3),
        ("R_cam", _F64_9),
        ("bbox2D_tight", _F64_4),
        ("bbox2D_proj", _F64_4),
        ("bbox2D_trunc", _F64_4),
        ("truncation", pa.float64()),
        ("visibility", pa.float64()),
        ("depth", pa.float64()),
        ("s_obj", pa.float64()),
        ("geom_truncation", pa.float64()),
        ("iou_tight_proj", pa.float64()),
        # additions of this stage (docs/data_contracts.md)
        ("footprint_source", pa.string()),
        ("footprint_w", pa.float64()),
        ("footprint_h", pa.float64()),
        ("record", pa.string()),
    ]
)
ANNOTATION_COLUMNS = tuple(ANNOTATION_SCHEMA.names)

REJECT_SCHEMA = pa.schema(
    [
        ("stage", pa.string()),
        ("ann_id", pa.int64()),
        ("sample_id", pa.string()),
        ("record", pa.string()),
        ("reason", pa.string()),
    ]
)

_ANN_RECORD = re.compile(r"^annotations\[(\d+)\] \(id (.*)\)$")
_IMG_RECORD = re.compile(r"^images\[(\d+)\] \(id (.*)\)$")
_NOT_IN_IMAGES = re.compile(r"^image_id (\S+) is not in images$")
_FOOTPRINT_KEYS = ("bbox2D_tight", "bbox2D_trunc", "bbox2D_proj")


@dataclass
class FilterResult:
    """The kept annotations, the rejects (all records the filter saw), and the retention table."""

    kept: pa.Table
    rejects: pa.Table
    retention: dict


# ---------------------------------------------------------------- tables


def rejects_table(rows: list[dict]) -> pa.Table:
    """A rejects table (docs/data_contracts.md) from dicts with stage/ann_id/sample_id/record/reason."""
    cols = {name: [r.get(name, -1 if name == "ann_id" else "") for r in rows] for name in REJECT_SCHEMA.names}
    return pa.table(cols, schema=REJECT_SCHEMA)


def fixed_list(values: np.ndarray, width: int) -> pa.FixedSizeListArray:
    """(N, width) float64 -> a fixed-size list<float64>[width] Arrow column."""
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float64).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, width)


# ---------------------------------------------------------------- flattening


def _floats(values: list[Any], width: int) -> np.ndarray:
    """Rows of `width` floats (N, width); a malformed row becomes NaN instead of an exception."""
    try:
        arr = np.asarray(values, dtype=np.float64)
        if arr.shape == (len(values), width):
            return arr
    except (TypeError, ValueError):
        pass
    out = np.full((len(values), width), np.nan)
    for i, v in enumerate(values):
        try:
            out[i] = np.asarray(v, dtype=np.float64).reshape(width)
        except (TypeError, ValueError):
            pass
    return out


def _scalar_floats(anns: list[dict], key: str) -> np.ndarray:
    """(N,) floats of a scalar field; missing -> -1 (unknown), malformed/None -> NaN."""
    return _floats([[a.get(key, UNSET)] for a in anns], 1)[:, 0]


def _ints(values: list[Any]) -> np.ndarray:
    """(N,) int64; a value that is not an integer becomes -1."""
    try:
        return np.asarray(values, dtype=np.int64)
    except (TypeError, ValueError, OverflowError):
        out = np.full(len(values), -1, dtype=np.int64)
        for i, v in enumerate(values):
            try:
                out[i] = int(v)
            except (TypeError, ValueError, OverflowError):
                pass
        return out


_U3, _U4, _U33 = [UNSET] * 3, [UNSET] * 4, [[UNSET] * 3] * 3
# Layout of the per-annotation float block: name -> (first column, width).
_BLOCK = {
    "center_cam": (0, 3),
    "dimensions": (3, 3),
    "R_cam": (6, 9),
    "bbox2D_tight": (15, 4),
    "bbox2D_proj": (19, 4),
    "bbox2D_trunc": (23, 4),
    "truncation": (27, 1),
    "visibility": (28, 1),
}
_BLOCK_WIDTH = 29


def _block_row(a: dict) -> list:
    R = a["R_cam"]
    return (
        a["center_cam"]
        + a["dimensions"]
        + R[0]
        + R[1]
        + R[2]
        + a["bbox2D_tight"]
        + a["bbox2D_proj"]
        + a["bbox2D_trunc"]
        + [a["truncation"], a["visibility"]]
    )


def _block_fast(anns: list[dict]) -> np.ndarray | None:
    """All float fields of every annotation as one (N, 29) array by list concatenation (records
    as the Omni3D release and the reader give them); None when any record does not fit."""
    try:
        rows = [_block_row(a) for a in anns]
        if any(len(r) != _BLOCK_WIDTH for r in rows):
            return None
        flat = np.fromiter(itertools.chain.from_iterable(rows), dtype=np.float64, count=_BLOCK_WIDTH * len(rows))
    except (KeyError, TypeError, ValueError, IndexError):
        return None
    return flat.reshape(len(anns), _BLOCK_WIDTH)


def _block_safe(anns: list[dict]) -> np.ndarray:
    """The same (N, 29) block field by field; a malformed field becomes NaN."""
    block = np.empty((len(anns), _BLOCK_WIDTH))
    for key, (c, w) in _BLOCK.items():
        if w == 1:
            block[:, c] = _scalar_floats(anns, key)
        else:
            default = _U33 if key == "R_cam" else [UNSET] * w
            block[:, c : c + w] = _floats(
                [np.ravel(np.asarray(a.get(key, default), dtype=object)).tolist() for a in anns], w
            )
    return block


def float_block(anns: list[dict]) -> dict[str, np.ndarray]:
    """center_cam (N, 3), dimensions (N, 3), R_cam (N, 9), the three 2D boxes (N, 4), truncation
    and visibility (N,) of the annotations (missing -> -1, malformed -> NaN)."""
    block = _block_fast(anns)
    block = _block_safe(anns) if block is None else block
    return {k: (block[:, c] if w == 1 else block[:, c : c + w]) for k, (c, w) in _BLOCK.items()}


def source_name(path: str | Path, image_root: str | Path) -> str:
    """The JSON path relative to the image root's parent when possible (docs/data_contracts.md)."""
    try:
        return Path(path).resolve().relative_to(Path(image_root).resolve().parent).as_posix()
    except ValueError:
        return Path(path).as_posix()


def dataset_name(ds: Omni3DDataset) -> str:
    """info.name, else the file name before its split suffix (KITTI_train.json -> KITTI)."""
    info = ds.info if isinstance(ds.info, dict) else {}
    return str(info.get("name") or Path(ds.path).stem.rsplit("_", 1)[0])


@contextmanager
def _gc_paused():
    """Building millions of small lists triggers full GC passes over every record dict; they
    find nothing to free here, so pause the collector (restored afterwards)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def flatten_dataset(ds: Omni3DDataset, raw_index: np.ndarray, source: str, image_root: str) -> dict[str, np.ndarray]:
    """Columns (numpy arrays, one entry per valid annotation) of a loaded dataset file.

    raw_index (N,) is each annotation's index in the file's raw `annotations` list.
    """
    with _gc_paused():
        return _flatten(ds, raw_index, source, image_root)


SPLIT_ALIASES = {"training": "train", "validation": "val", "testing": "test"}


def split_name(info: dict) -> str:
    """The split a record trains or tests in: info.partition (the KITTI conversion's fixed part of a
    root) else info.split, lower-cased, KITTI / Omni3D spellings mapped (Train, training -> train)."""
    name = str(info.get("partition") or info.get("split", "")).lower()
    return SPLIT_ALIASES.get(name, name)


def _flatten(ds: Omni3DDataset, raw_index: np.ndarray, source: str, image_root: str) -> dict[str, np.ndarray]:
    anns, images = ds.annotations, ds.images
    n = len(anns)
    img_ids = _ints([im["id"] for im in images])  # (I,)
    order = np.argsort(img_ids)
    image_id = _ints([a["image_id"] for a in anns])  # (N,)
    ii = order[np.searchsorted(img_ids[order], image_id)] if n else np.zeros(0, np.int64)  # (N,) image row
    info = ds.info if isinstance(ds.info, dict) else {}
    ann_id = _ints([a.get("id", -1) for a in anns])
    cols = {
        "ann_id": ann_id,
        "image_id": image_id,
        "dataset": np.full(n, dataset_name(ds), dtype=object),
        "split": np.full(n, split_name(info), dtype=object),
        "source_file": np.full(n, source, dtype=object),
        "image_root": np.full(n, image_root, dtype=object),
        "file_path": np.array([im["file_path"] for im in images] + [""], dtype=object)[ii],
        "width": np.array([int(im["width"]) for im in images] + [0], dtype=np.int32)[ii],
        "height": np.array([int(im["height"]) for im in images] + [0], dtype=np.int32)[ii],
        "K": _floats([sum(im["K"], []) for im in images], 9)[ii] if n else np.zeros((0, 9)),
        "category_id": _ints([a["category_id"] for a in anns]).astype(np.int32),
        "category_name": np.array([str(a["category_name"]) for a in anns], dtype=object),
        "valid3D": np.array([bool(a.get("valid3D", True)) for a in anns], dtype=bool),
        "behind_camera": np.array([bool(a.get("behind_camera", False)) for a in anns], dtype=bool),
        "record": np.array(
            [f"{source}: annotations[{j}] (id {a.get('id', '?')})" for j, a in zip(raw_index.tolist(), anns)],
            dtype=object,
        ),
        **float_block(anns),
    }
    return cols


def reader_rejects(ds: Omni3DDataset, source: str) -> tuple[list[dict], int]:
    """Rejects rows for the records load_omni3d skipped, and the number of skipped annotations.

    An annotation skipped because its image was skipped gets the image's reason.
    """
    image_reason = {}
    rows = []
    for sk in ds.skipped:
        m = _IMG_RECORD.match(sk.record)
        if m:
            image_reason[m.group(2)] = sk.reason
            rows.append(
                {
                    "stage": STAGE,
                    "ann_id": -1,
                    "record": f"{source}: {sk.record}",
                    "reason": f"reader: image rejected: {sk.reason}",
                }
            )
    n_ann = 0
    for sk in ds.skipped:
        m = _ANN_RECORD.match(sk.record)
        if not m:
            continue
        n_ann += 1
        reason = sk.reason
        img = _NOT_IN_IMAGES.match(reason)
        if img and img.group(1) in image_reason:
            reason = f"image {img.group(1)} rejected: {image_reason[img.group(1)]}"
        rows.append(
            {
                "stage": STAGE,
                "ann_id": _int_or(m.group(2), -1),
                "record": f"{source}: {sk.record}",
                "reason": f"reader: {reason}",
                "_raw_index": int(m.group(1)),
            }
        )
    return rows, n_ann


def _int_or(text: str, default: int) -> int:
    try:
        return int(text)
    except ValueError:
        return default


def load_file(path: str | Path, image_root: str | Path) -> tuple[dict[str, np.ndarray], list[dict], str]:
    """Read one dataset JSON (bad records skipped, not raised) -> columns, reader rejects, dataset name."""
    ds = load_omni3d(path, image_root=image_root, on_error="skip")
    source = source_name(path, image_root)
    rejects, n_skipped = reader_rejects(ds, source)
    skipped_idx = {r.pop("_raw_index") for r in rejects if "_raw_index" in r}
    n_raw = len(ds.annotations) + n_skipped
    raw_index = np.array([i for i in range(n_raw) if i not in skipped_idx], dtype=np.int64)
    name = dataset_name(ds)
    for r in rejects:
        r["dataset"] = name
    return flatten_dataset(ds, raw_index, source, Path(image_root).as_posix()), rejects, name


def concat_columns(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    if not parts:
        raise ValueError("no dataset files to concatenate")
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


# ---------------------------------------------------------------- the rules (vectorised)


def is_set(boxes: np.ndarray) -> np.ndarray:
    """(N, 4) -> (N,): a 2D box is unset when all four values are -1 (Omni3D)."""
    return ~np.all(boxes == UNSET, axis=1)


def box_area(boxes: np.ndarray) -> np.ndarray:
    """(N, 4) xyxy -> (N,) areas (0 for inverted boxes)."""
    return np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(boxes[:, 3] - boxes[:, 1], 0, None)


def paired_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of row i of a (N, 4) with row i of b (N, 4) -> (N,)."""
    iw = np.clip(np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0]), 0, None)
    ih = np.clip(np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1]), 0, None)
    inter = iw * ih
    union = box_area(a) + box_area(b) - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def footprint(cols: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The footprint box (N, 4) (tight, else trunc, else proj; NaN when none) and its source (N,)."""
    n = len(cols["ann_id"])
    box, source = np.full((n, 4), np.nan), np.full(n, "", dtype=object)
    for key in reversed(_FOOTPRINT_KEYS):  # later keys are overwritten by earlier (preferred) ones
        m = is_set(cols[key])
        box[m], source[m] = cols[key][m], key
    return box, source


def min_corner_z(cols: dict[str, np.ndarray]) -> np.ndarray:
    """(N,) smallest corner z of each valid 3D box (NaN where not valid3D).

    Corner z = cz + R[2] . (s * [l, h, w] / 2) over the sign patterns s, so its minimum is
    cz - sum_j |R[2, j]| * half_j: exact, without building the 8 corners."""
    half = cols["dimensions"][:, [2, 1, 0]] / 2.0  # (N, 3) local (x, y, z) half extents = (l, h, w) / 2
    z = cols["center_cam"][:, 2] - np.sum(np.abs(cols["R_cam"][:, 6:9]) * half, axis=1)  # (N,)
    return np.where(cols["valid3D"], z, np.nan)


def derived_columns(cols: dict[str, np.ndarray], cfg: FilterConfig) -> None:
    """Add depth, s_obj, footprint, IoU, geometric truncation and the nuScenes flag (in place)."""
    cols["depth"] = cols["center_cam"][:, 2].copy()
    cols["s_obj"] = cols["dimensions"].mean(axis=1)
    fp, src = footprint(cols)
    cols["footprint_source"], cols["footprint_w"], cols["footprint_h"] = src, fp[:, 2] - fp[:, 0], fp[:, 3] - fp[:, 1]
    tight, proj, trunc = cols["bbox2D_tight"], cols["bbox2D_proj"], cols["bbox2D_trunc"]
    both = is_set(tight) & is_set(proj)
    cols["iou_tight_proj"] = np.where(both, paired_iou(tight, proj), np.nan)
    proj_area = box_area(proj)
    ratio = np.divide(box_area(trunc), proj_area, out=np.zeros_like(proj_area), where=proj_area > 0)
    geom = np.where(is_set(trunc), 1.0 - ratio, 1.0)  # proj set, trunc unset: nothing in view
    cols["geom_truncation"] = np.where(is_set(proj), geom, np.nan)
    names = [n.lower() for n in cfg.nuscenes_names]
    nus = [d for d in set(cols["dataset"].tolist()) if any(n in str(d).lower() for n in names)]
    cols["is_nuscenes"] = np.isin(cols["dataset"], np.array(nus, dtype=object))
    cols["min_corner_z"] = min_corner_z(cols)


def _duplicate(cols: dict[str, np.ndarray]) -> np.ndarray:
    """(N,) True for an ann_id already seen earlier in input order."""
    ids = cols["ann_id"]
    order = np.argsort(ids, kind="stable")
    dup_sorted = np.zeros(len(ids), dtype=bool)
    dup_sorted[1:] = ids[order][1:] == ids[order][:-1]
    dup = np.zeros(len(ids), dtype=bool)
    dup[order] = dup_sorted
    return dup & (ids >= 0)


Cols = dict[str, np.ndarray]


def _meta_pass(value: np.ndarray, ok: np.ndarray, cfg: FilterConfig) -> np.ndarray:
    unknown = (value < 0) if cfg.unknown_passes else np.zeros_like(ok)
    return ok | unknown


def _vis_threshold(cols: Cols, cfg: FilterConfig) -> np.ndarray:
    return np.where(cols["is_nuscenes"], cfg.min_visibility_nuscenes, cfg.min_visibility)


def _vals(c: Cols, key: str, idx: np.ndarray) -> list:
    return c[key][idx].tolist()


# Each rule: fails(cols, cfg) -> (N,) bool, and why(cols, idx, cfg) -> one reason per failing row in idx.
def _fails_behind(c: Cols, g: FilterConfig) -> np.ndarray:
    return c["behind_camera"] | ~(c["min_corner_z"] > 0)


def _why_behind(c: Cols, idx: np.ndarray, g: FilterConfig) -> list[str]:
    return [
        "behind the camera (behind_camera flag)" if flag else f"behind the camera (a corner has z = {z:.3f} <= 0)"
        for flag, z in zip(_vals(c, "behind_camera", idx), _vals(c, "min_corner_z", idx))
    ]


def _fails_footprint(c: Cols, g: FilterConfig) -> np.ndarray:
    m = g.min_footprint_px - EPS
    return ~((c["footprint_w"] >= m) & (c["footprint_h"] >= m))


def _why_footprint(c: Cols, idx: np.ndarray, g: FilterConfig) -> list[str]:
    m = g.min_footprint_px
    return [
        f"2D footprint {w:.2f}x{h:.2f} px < {m:g}x{m:g} ({src})"
        if src
        else "2D footprint: no 2D box (bbox2D_tight, bbox2D_trunc and bbox2D_proj all unset)"
        for w, h, src in zip(
            _vals(c, "footprint_w", idx), _vals(c, "footprint_h", idx), _vals(c, "footprint_source", idx)
        )
    ]


def _fails_visibility(c: Cols, g: FilterConfig) -> np.ndarray:
    return ~_meta_pass(c["visibility"], c["visibility"] >= _vis_threshold(c, g) - EPS, g)


def _why_visibility(c: Cols, idx: np.ndarray, g: FilterConfig) -> list[str]:
    return [
        f"visibility {v:.3f} < {g.min_visibility_nuscenes:g} (nuScenes)"
        if nus
        else f"visibility {v:.3f} < {g.min_visibility:g}"
        for v, nus in zip(_vals(c, "visibility", idx), _vals(c, "is_nuscenes", idx))
    ]


def _fails_iou(c: Cols, g: FilterConfig) -> np.ndarray:
    return np.isfinite(c["iou_tight_proj"]) & ~(c["iou_tight_proj"] > g.min_iou_tight_proj + EPS)


def _fails_geom(c: Cols, g: FilterConfig) -> np.ndarray:
    return np.isfinite(c["geom_truncation"]) & ~(c["geom_truncation"] <= g.max_geom_truncation + EPS)


def _format(template: str, *keys: str):
    """why(): the template filled with the failing rows' values of keys (and the config as g)."""
    return lambda c, idx, g: [template.format(*vals, g=g) for vals in zip(*(_vals(c, k, idx) for k in keys))]


Rule = tuple[str, Callable[[Cols, FilterConfig], np.ndarray], Callable[[Cols, np.ndarray, FilterConfig], list[str]]]

# (rule key, fails, why), in the order they are checked; a reject records the first that fails.
RULES: tuple[Rule, ...] = (
    ("no_id", lambda c, g: c["ann_id"] < 0, lambda c, idx, g: ["annotation has no integer id"] * len(idx)),
    ("duplicate_id", lambda c, g: _duplicate(c), _format("duplicate ann_id {} (kept its first record)", "ann_id")),
    ("valid3D", lambda c, g: ~c["valid3D"], lambda c, idx, g: ["valid3D is false"] * len(idx)),
    ("behind_camera", _fails_behind, _why_behind),
    ("footprint", _fails_footprint, _why_footprint),
    (
        "metadata_nan",
        lambda c, g: ~np.isfinite(c["truncation"]) | ~np.isfinite(c["visibility"]),
        _format("truncation/visibility not a number ({}, {})", "truncation", "visibility"),
    ),
    (
        "truncation",
        lambda c, g: ~_meta_pass(c["truncation"], c["truncation"] <= g.max_truncation + EPS, g),
        _format("truncation {:.3f} > {g.max_truncation:g}", "truncation"),
    ),
    ("visibility", _fails_visibility, _why_visibility),
    (
        "iou_tight_proj",
        _fails_iou,
        _format("IoU(bbox2D_tight, bbox2D_proj) {:.4f} <= {g.min_iou_tight_proj:g}", "iou_tight_proj"),
    ),
    (
        "geom_truncation",
        _fails_geom,
        _format("geometric truncation {:.4f} > {g.max_geom_truncation:g}", "geom_truncation"),
    ),
)
RULE_KEYS = ("reader",) + tuple(r[0] for r in RULES)


def first_failing_rule(cols: dict[str, np.ndarray], cfg: FilterConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per row: index into RULES of the first failing rule (-1 = kept) (N,), and its reason (N,)."""
    n = len(cols["ann_id"])
    rule = np.full(n, -1, dtype=np.int64)
    reason = np.full(n, "", dtype=object)
    with np.errstate(invalid="ignore"):
        for k, (_, fails, why) in enumerate(RULES):
            new = np.nonzero((rule < 0) & fails(cols, cfg))[0]
            rule[new] = k
            reason[new] = why(cols, new, cfg)
    return rule, reason


# ---------------------------------------------------------------- the stage


def kept_table(cols: dict[str, np.ndarray], keep: np.ndarray) -> pa.Table:
    """The annotations.parquet table of the kept rows (schema ANNOTATION_SCHEMA)."""
    arrays = []
    for f in ANNOTATION_SCHEMA:
        v = cols[f.name][keep]
        if pa.types.is_fixed_size_list(f.type):
            arrays.append(fixed_list(v, f.type.list_size))
        else:
            arrays.append(pa.array(v.tolist() if v.dtype == object else v, type=f.type))
    return pa.Table.from_arrays(arrays, schema=ANNOTATION_SCHEMA)


def retention_table(
    datasets: list[str], cols: dict[str, np.ndarray], rule: np.ndarray, reader_rows: list[dict]
) -> dict:
    """Per-dataset raw -> after-geometric counts (paper Tab. "Per-dataset retention"), with rule counts."""
    rows = []
    for name in sorted(set(datasets)):
        mine = cols["dataset"] == name
        n_reader = sum(1 for r in reader_rows if r["dataset"] == name and ": annotations[" in r["record"])
        by_rule = {"reader": n_reader}
        for k, (key, _, _) in enumerate(RULES):
            by_rule[key] = int(np.sum(mine & (rule == k)))
        raw, kept = int(mine.sum()) + n_reader, int(np.sum(mine & (rule < 0)))
        rows.append(
            {
                "dataset": name,
                "raw": raw,
                "after_geometric": kept,
                "pct": round(100.0 * kept / raw, 1) if raw else 0.0,
                "rejected_by_rule": by_rule,
            }
        )
    raw, kept = sum(r["raw"] for r in rows), sum(r["after_geometric"] for r in rows)
    total_rules = {k: sum(r["rejected_by_rule"][k] for r in rows) for k in RULE_KEYS}
    total = {
        "dataset": "Total",
        "raw": raw,
        "after_geometric": kept,
        "pct": round(100.0 * kept / raw, 1) if raw else 0.0,
        "rejected_by_rule": total_rules,
    }
    n_img = sum(1 for r in reader_rows if ": images[" in r["record"])
    return {"stage": STAGE, "datasets": rows, "total": total, "images_rejected_by_reader": n_img}


def filter_columns(parts: list[tuple[dict[str, np.ndarray], list[dict], str]], cfg: FilterConfig) -> FilterResult:
    """Apply the rules to flattened files (from load_file) -> kept table, rejects, retention."""
    cols = concat_columns([p[0] for p in parts])
    reader_rows = [r for p in parts for r in p[1]]
    derived_columns(cols, cfg)
    rule, reason = first_failing_rule(cols, cfg)
    keep = rule < 0
    rej = np.nonzero(~keep)[0]
    n = len(rej)
    rule_rejects = pa.Table.from_arrays(
        [
            pa.array([STAGE] * n, pa.string()),
            pa.array(cols["ann_id"][rej], pa.int64()),
            pa.array([""] * n, pa.string()),
            pa.array(cols["record"][rej], pa.string()),
            pa.array(reason[rej], pa.string()),
        ],
        schema=REJECT_SCHEMA,
    )
    rejects = pa.concat_tables([rejects_table([{**r, "stage": STAGE} for r in reader_rows]), rule_rejects])
    retention = retention_table([p[2] for p in parts], cols, rule, reader_rows)
    return FilterResult(kept_table(cols, keep), rejects, retention)


def resolve_inputs(patterns: list[str], base: str | Path = ".") -> list[Path]:
    """Files matching the globs (relative to base), sorted and de-duplicated; DataError if none."""
    found: list[Path] = []
    for pat in patterns:
        full = pat if Path(pat).is_absolute() else str(Path(base) / pat)
        found += [Path(p) for p in sorted(glob.glob(full))]
    files = list(dict.fromkeys(found))
    if not files:
        raise DataError(", ".join(patterns), None, "filter.inputs matched no dataset JSON file")
    return files


def filter_files(files: list[Path], image_root: str | Path, cfg: FilterConfig, progress: bool = False) -> FilterResult:
    """Read each dataset JSON (bad records become rejects) and apply the geometric filter."""
    return filter_pairs([(f, image_root) for f in files], cfg, progress)


def filter_pairs(pairs: list[tuple[Path, str | Path]], cfg: FilterConfig, progress: bool = False) -> FilterResult:
    """filter_files for (dataset JSON, its own image root) pairs: several sources in one table."""
    from tqdm import tqdm

    bar = tqdm(pairs, desc="filter: read", unit="file", disable=not progress)
    return filter_columns([load_file(f, root) for f, root in bar], cfg)


def resolve_sources(sources: list[dict], base: str | Path = ".") -> list[tuple[Path, str]]:
    """[{dataset: glob, image_root}] -> (file, image root) pairs, roots relative to base unless absolute."""
    pairs: list[tuple[Path, str]] = []
    for src in sources:
        root = src["image_root"] if Path(src["image_root"]).is_absolute() else str(Path(base) / src["image_root"])
        pairs += [(f, root) for f in resolve_inputs([src["dataset"]], base) if (f, root) not in pairs]
    return pairs


def retention_markdown(ret: dict) -> str:
    lines = ["| Dataset | Anns (raw) | After geom. | % |", "|---|---:|---:|---:|"]
    for r in ret["datasets"] + [ret["total"]]:
        lines.append(f"| {r['dataset']} | {r['raw']:,} | {r['after_geometric']:,} | {r['pct']:.1f} |")
    return "\n".join(lines) + "\n"


def retention_csv(ret: dict) -> str:
    head = ["dataset", "raw", "after_geometric", "pct"] + [f"rejected_{k}" for k in RULE_KEYS]
    lines = [",".join(head)]
    for r in ret["datasets"] + [ret["total"]]:
        vals = [r["dataset"], r["raw"], r["after_geometric"], r["pct"]] + [r["rejected_by_rule"][k] for k in RULE_KEYS]
        lines.append(",".join(str(v) for v in vals))
    return "\n".join(lines) + "\n"


def run_filter(
    cfg: FilterConfig,
    out: str | Path,
    rejects_out: str | Path,
    metrics_out: str | Path,
    base: str | Path = ".",
    progress: bool = True,
    sources: list[dict] | None = None,
) -> FilterResult:
    """The DVC stage: resolve filter.inputs (or `sources`: [{dataset, image_root}], each JSON with
    its own image root, e.g. params real_training.sources), filter, write annotations / rejects /
    retention (.json/.md/.csv)."""
    if sources is None:
        sources = [{"dataset": pat, "image_root": cfg.image_root} for pat in cfg.inputs]
    pairs = resolve_sources(sources, base)
    result = filter_pairs(pairs, cfg, progress=progress)
    result.retention["inputs"] = [source_name(f, root) for f, root in pairs]
    result.retention["thresholds"] = {k: v for k, v in vars(cfg).items() if k not in ("inputs", "image_root")}
    write_parquet(result.kept, out)
    write_parquet(result.rejects, rejects_out)
    metrics_out = Path(metrics_out)
    atomic_write_json(metrics_out, result.retention, indent=2)
    atomic_write_text(metrics_out.with_suffix(".md"), retention_markdown(result.retention))
    atomic_write_text(metrics_out.with_suffix(".csv"), retention_csv(result.retention))
    return result


__all__ = [
    "ANNOTATION_COLUMNS",
    "ANNOTATION_SCHEMA",
    "REJECT_SCHEMA",
    "RULES",
    "RULE_KEYS",
    "FilterResult",
    "filter_columns",
    "filter_files",
    "filter_pairs",
    "resolve_sources",
    "first_failing_rule",
    "flatten_dataset",
    "load_file",
    "rejects_table",
    "resolve_inputs",
    "retention_csv",
    "retention_markdown",
    "run_filter",
    "write_parquet",
]
