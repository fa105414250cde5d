"""The auto-labeling job's unit of work: one inbox image -> refined 3D labels in the outbox.

Inbox layout (docs/orchestration.md, "The inbox"): an image `<stem>.jpg|.jpeg|.png` (a stem not
ending in `_depth`), its depth map `<stem>_depth.png|.npy` when its boxes are to be auto-labeled,
and a sidecar `<stem>.json`, written LAST (by rename) so a half-copied image is never picked up:

    {"K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],            the image's intrinsics (required)
     "depth": "<stem>_depth.png",                           a depth model's map (relative to the inbox;
     "depth_png_scale": 256.0,                               uint16 PNG = metres x scale, or .npy metres)
     "objects": [{"category": "car", "bbox2D": [x1, y1, x2, y2]}, ...]}     2D boxes to auto-label
or, for an upstream auto-labeler / detector,
    {"K": ..., "predictions": [<Omni3D results records: bbox XYWH, center_cam, dimensions, pose|R_cam,
                                category_name, score>, ...]}                 3D boxes to refine only

`process_item` writes the one-image Omni3D dataset (work dir), lifts the 2D boxes with the
auto-labeler (refineany3d.autolabel.run.autolabel_file: depth map + size priors), refines every
box (refineany3d.refine.predictions.refine_predictions, any make_decider backend) and writes the
outbox file `<stem>-<digest12>.json` atomically: an Omni3D DATASET JSON (the image with its K,
the categories, one annotation per refined box with its `refine` trace and the labeler's score),
whose info names the source image and its content digest. A box the labeler could not lift is
not in the annotations but counted in info.autolabel_rejects with its reason.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..categories import categories_json, category_id
from ..config import AutolabelConfig
from ..errors import DataError
from ..io.omni3d import UNSET_BOX2D, Omni3DDataset, load_results, prediction_box, read_json, save_omni3d, save_results

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
DEPTH_SUFFIX = "_depth"  # <stem>_depth.png / .npy: a depth map, never an image of its own
JOB = "autolabel-job"


@dataclass(frozen=True)
class InboxItem:
    """An image with its sidecar; `digest` = sha256 of the image, sidecar and depth-map bytes."""

    name: str
    image: Path
    sidecar: Path
    depth: Path | None
    digest: str


def digest_files(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        data = p.read_bytes()
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def sidecar_depth(inbox: Path, sidecar: Path) -> Path | None:
    """The depth map a sidecar names (may not exist yet), or None (unreadable sidecar or no depth)."""
    try:
        rel = json.loads(sidecar.read_text()).get("depth")
    except (OSError, ValueError, AttributeError):
        return None
    return inbox / rel if isinstance(rel, str) and rel else None


def scan_inbox(inbox: str | Path) -> tuple[list[InboxItem], list[str]]:
    """(items in name order, images still waiting for their sidecar). A file a sidecar names as its
    depth map, or named <anything>_depth.<ext>, is not an image of its own."""
    inbox = Path(inbox)
    items, waiting = [], []
    if not inbox.is_dir():
        raise DataError(inbox, None, "the inbox folder does not exist")
    depths = {d for d in (sidecar_depth(inbox, j) for j in inbox.glob("*.json")) if d is not None}
    for image in sorted(p for p in inbox.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()):
        sidecar = image.with_suffix(".json")
        if image in depths or image.stem.endswith(DEPTH_SUFFIX):
            continue
        if not sidecar.is_file():
            waiting.append(image.name)
            continue
        depth = sidecar_depth(inbox, sidecar)
        parts = [image, sidecar] + ([depth] if depth is not None and depth.is_file() else [])
        items.append(InboxItem(image.name, image, sidecar, depth, digest_files(parts)))
    return items, waiting


def output_path(outbox: str | Path, item: InboxItem) -> Path:
    return Path(outbox) / f"{Path(item.name).stem}-{item.digest[:12]}.json"


def output_complete(path: Path, digest: str) -> bool:
    """True when the outbox file is there, parses and belongs to this digest (written atomically)."""
    try:
        info = json.loads(path.read_text()).get("info", {})
    except (OSError, ValueError, AttributeError):
        return False
    return info.get("source_digest") == digest


# ---------------------------------------------------------------- sidecar -> one-image dataset


def image_id_of(digest: str) -> int:
    return int(digest[:12], 16)


def read_sidecar(item: InboxItem) -> dict:
    """The validated sidecar; DataError naming the file and the record."""
    raw = read_json(item.sidecar)
    if not isinstance(raw, dict) or "K" not in raw:
        raise DataError(item.sidecar, None, "a sidecar is a JSON object with 'K' (3x3)")
    K = np.asarray(raw["K"], dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise DataError(item.sidecar, "K", f"K must be a finite 3x3 matrix, got shape {K.shape}")
    if ("objects" in raw) == ("predictions" in raw):
        raise DataError(item.sidecar, None, "a sidecar has exactly one of 'objects' (2D boxes) or 'predictions'")
    for i, obj in enumerate(raw.get("objects", [])):
        b = np.asarray(obj.get("bbox2D", []) if isinstance(obj, dict) else [], dtype=np.float64)
        if b.shape != (4,) or not np.all(np.isfinite(b)) or b[2] < b[0] or b[3] < b[1]:
            raise DataError(item.sidecar, f"objects[{i}]", "bbox2D must be [x1, y1, x2, y2] with x2 >= x1, y2 >= y1")
        if not isinstance(obj.get("category"), str):
            raise DataError(item.sidecar, f"objects[{i}]", "needs a 'category' name")
    if raw.get("objects") is not None and item.depth is None:
        raise DataError(item.sidecar, "depth", "auto-labeling 2D boxes needs a depth map ('depth': file in the inbox)")
    return raw


def _category_id(obj: dict, where: str, sidecar: Path) -> int:
    if "category_id" in obj:
        return int(obj["category_id"])
    try:
        return category_id(obj["category"])
    except KeyError:
        raise DataError(sidecar, where, f"unknown category {obj['category']!r}: give its 'category_id'") from None


def item_image(item: InboxItem, sidecar: dict, inbox: Path) -> dict:
    from PIL import Image

    try:
        with Image.open(item.image) as im:
            width, height = im.size
    except OSError:
        raise DataError(item.image, None, "not a readable image") from None
    image = {
        "id": image_id_of(item.digest),
        "file_path": item.name,
        "width": width,
        "height": height,
        "K": np.asarray(sidecar["K"], dtype=np.float64).tolist(),
    }
    if item.depth is not None:
        image["depth_path"] = str(item.depth.relative_to(inbox))
    return image


def item_dataset(item: InboxItem, sidecar: dict, inbox: Path) -> Omni3DDataset:
    """The one-image dataset: the 2D boxes as annotations (no 3D box yet)."""
    image = item_image(item, sidecar, inbox)
    anns = []
    for i, obj in enumerate(sidecar.get("objects", [])):
        anns.append(
            {
                "id": i + 1,
                "image_id": image["id"],
                "category_id": _category_id(obj, f"objects[{i}]", item.sidecar),
                "category_name": obj["category"],
                "bbox2D_tight": [float(v) for v in obj["bbox2D"]],
                "bbox2D_proj": list(UNSET_BOX2D),
                "bbox2D_trunc": list(UNSET_BOX2D),
                "valid3D": False,
                "truncation": -1.0,
                "visibility": -1.0,
            }
        )
    names = [a["category_name"] for a in anns] + [p.get("category_name", "") for p in sidecar.get("predictions", [])]
    try:
        cats = categories_json(sorted({n for n in names if n}))
    except KeyError:
        cats = [{"id": a["category_id"], "name": a["category_name"]} for a in anns]
    return Omni3DDataset({"name": "inbox", "source": item.name}, [image], cats, anns)


def write_predictions(item: InboxItem, sidecar: dict, image_id: int, path: Path) -> Path:
    """An upstream sidecar's predictions as a results JSON of this image, validated on read: a bad
    record is named in the SIDECAR (its `predictions[i]`), never in the job's work file. A record
    with only a `category_name` gets its Omni3D category id."""
    preds = []
    for i, p in enumerate(sidecar["predictions"]):
        if not isinstance(p, dict):
            raise DataError(
                item.sidecar, f"predictions[{i}]", "a prediction is a JSON object (an Omni3D results record)"
            )
        p = dict(p, image_id=image_id)
        if "category_id" not in p and isinstance(p.get("category_name"), str):
            p["category_id"] = _category_id({"category": p["category_name"]}, f"predictions[{i}]", item.sidecar)
        preds.append(p)
    save_results(preds, path)
    try:
        load_results(path)
    except DataError as e:
        raise DataError(item.sidecar, str(e.record).replace("prediction[", "predictions[", 1), e.reason) from None
    return path


# ---------------------------------------------------------------- the work


def label_item(
    ds_path: Path, inbox: Path, work: Path, cfg: AutolabelConfig, priors, sidecar: dict
) -> tuple[Path, dict]:
    """Lift the 2D boxes (autolabel_file with the sidecar's depth map); (results JSON, its summary)."""
    from ..autolabel.run import autolabel_file

    cfg = replace(
        cfg,
        depth_source="files",
        depth_dir="",
        depth_png_scale=float(sidecar.get("depth_png_scale", cfg.depth_png_scale)),
    )
    summary = autolabel_file(ds_path, inbox, work, cfg, priors, progress=False)
    return work / f"{ds_path.stem}_results.json", summary


def refined_annotations(refined: list[dict], image_id: int) -> list[dict]:
    """Refined predictions -> Omni3D annotations (3D box from the refined prediction)."""
    anns = []
    for i, p in enumerate(refined):
        x, y, w, h = (float(v) for v in p["bbox"])
        box = prediction_box(p)
        anns.append(
            {
                "id": i + 1,
                "image_id": image_id,
                "category_id": int(p["category_id"]),
                "category_name": p["category_name"],
                "bbox2D_tight": [x, y, x + w, y + h],
                "bbox2D_proj": list(UNSET_BOX2D),
                "bbox2D_trunc": list(UNSET_BOX2D),
                "valid3D": True,
                "behind_camera": False,
                **box.to_json(),
                "depth": box.depth,
                "score": float(p["score"]),
                "refine": p.get("refine", {}),
            }
        )
    return anns


def process_item(
    item: InboxItem,
    inbox: str | Path,
    outbox: str | Path,
    work_dir: str | Path,
    spec: str,
    autolabel_cfg: AutolabelConfig,
    priors=None,
    t_max: int = 2,
    threads: int = 2,
) -> dict:
    """Auto-label (objects) or take (predictions), refine, write the outbox file; returns a summary."""
    from ..refine.predictions import refine_predictions

    inbox, work = Path(inbox), Path(work_dir) / item.digest[:16]
    sidecar = read_sidecar(item)
    ds = item_dataset(item, sidecar, inbox)
    image_id = ds.images[0]["id"]
    ds_path = save_omni3d(ds, work / "item.json")
    rejects: list[dict] = []
    if "objects" in sidecar:
        if priors is None:
            raise ValueError("auto-labeling needs size priors (refineany3d.autolabel.run.load_priors)")
        pred_path, summary = label_item(ds_path, inbox, work, autolabel_cfg, priors, sidecar)
        rejects = summary["reject_examples"] if summary["rejects"] else []
        source = "autolabel"
    else:
        pred_path, summary, source = write_predictions(item, sidecar, image_id, work / "upstream.json"), {}, "upstream"
    refined_path = work / "refined.json"
    r = refine_predictions(pred_path, ds_path, inbox, spec, refined_path, t_max=t_max, threads=threads, progress=False)
    refined = load_results(refined_path)[0] if r["objects"] else []
    info = {
        "name": "autolabel-job",
        "job": JOB,
        "source_image": item.name,
        "source_digest": item.digest,
        "boxes_from": source,
        "refine_backend": r["backend"],
        "t_max": t_max,
        "autolabel_rejects": summary.get("rejects", 0),
        "autolabel_reject_examples": rejects,
    }
    out = Omni3DDataset(info, ds.images, ds.categories, refined_annotations(refined, image_id))
    path = save_omni3d(out, output_path(outbox, item))
    return {
        "name": item.name,
        "output": str(path),
        "boxes_from": source,
        "objects": r["objects"],
        "moved": r["moved"],
        "rejects": summary.get("rejects", 0),
        "backend": r["backend"],
    }


# ---------------------------------------------------------------- one decider per process


_DECIDERS: dict[tuple[str, int, int], object] = {}


def _cached_factory(spec: str, threads: int = 2, seed: int = 0, **kw):
    from ..refine.backends import make_decider

    key = (spec.split(":", 1)[1], threads, seed)
    if key not in _DECIDERS:
        _DECIDERS[key] = make_decider(key[0], threads=threads, seed=seed)
    return _DECIDERS[key]


def cached_backend(spec: str) -> str:
    """A make_decider spec that builds `spec` once per process and reuses it for every image
    (refine_predictions builds its decider per call; a local VLM must not load per image)."""
    from ..refine.backends import BACKENDS, register_backend

    if "job-cached" not in BACKENDS:
        register_backend("job-cached", _cached_factory)
    return f"job-cached:{spec}"


# ---------------------------------------------------------------- filling an inbox (demo, tests)


def drop_into_inbox(
    dataset: str | Path, image_root: str | Path, inbox: str | Path, limit: int = 0, box_field: str = "bbox2D_tight"
) -> list[str]:
    """Put the images of an Omni3D dataset into an inbox the way an uploader must: image and depth
    map first, the sidecar (K + the 2D boxes of the annotations, no 3D) last, each by rename.
    Images need a `depth_path`. Returns the image names dropped."""
    from ..io.atomic import atomic_write_bytes, atomic_write_json
    from ..io.omni3d import load_omni3d

    ds, root, inbox = load_omni3d(dataset), Path(image_root), Path(inbox)
    by_image = ds.annotations_by_image()
    names = []
    for image in ds.images[: limit or None]:
        if not image.get("depth_path"):
            raise DataError(dataset, f"image {image['id']}", "needs a depth_path to be auto-labeled")
        stem = f"{Path(image['file_path']).stem}_{image['id']}"
        src, depth = root / image["file_path"], root / image["depth_path"]
        objects = [
            {"category": a["category_name"], "bbox2D": a[box_field]}
            for a in by_image[int(image["id"])]
            if a.get(box_field, UNSET_BOX2D)[0] != -1 and a["category_name"] != "dontcare"
        ]
        atomic_write_bytes(inbox / f"{stem}{src.suffix}", src.read_bytes())
        atomic_write_bytes(inbox / f"{stem}_depth{depth.suffix}", depth.read_bytes())
        atomic_write_json(
            inbox / f"{stem}.json", {"K": image["K"], "depth": f"{stem}_depth{depth.suffix}", "objects": objects}
        )
        names.append(f"{stem}{src.suffix}")
    return names


__all__ = [
    "InboxItem",
    "cached_backend",
    "digest_files",
    "drop_into_inbox",
    "image_id_of",
    "item_dataset",
    "output_complete",
    "output_path",
    "process_item",
    "read_sidecar",
    "refined_annotations",
    "scan_inbox",
]
