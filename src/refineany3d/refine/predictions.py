"""`refineany3d refine`: refine the depth of a detector's (or auto-labeler's) 3D boxes.

    refineany3d refine --pred FILE.json|DIR --dataset FILE.json --image-root DIR --model PATH|BACKEND
        [--t-max 2] --out FILE.json|DIR [--trace FILE.parquet] [--viz DIR] [--threads 2]

Input: an Omni3D results JSON (a list of predictions) or a KITTI result folder (NNNNNN.txt, 16
columns, matched to the dataset's images by file stem, as `convert kitti-results` does). The
dataset JSON gives each image's file, size and intrinsics K. An image without K gets the
DEFAULT K: focal fx = fy = max(H, W) px, principal point at the image centre ((W-1)/2, (H-1)/2)
in this project's pixel-centre convention; each output record says which one it used
(`refine.K` = "dataset" | "default", also in the trace).

Each prediction's fixed crop is built ONCE, around its 2D box (`bbox`, XYWH) with the 1.5x
margin, or, when that box is unset/degenerate, around its projected cuboid's envelope clipped to
the image. The loop (refine.loop) then moves only the depth, along the camera ray.

Output: the same format. Omni3D: every record unchanged except center_cam, bbox3D and depth,
plus a `refine` entry (backend, input depth, tokens per step, K source). KITTI: the same files
and rows; only the location x y z (KITTI bottom centre, refined along the ray) is rewritten, and
only for rows whose depth changed; every other token (type, truncation, occlusion, alpha, 2D box,
dimensions, rotation, score) is copied verbatim. Result files of frames that are not in the
dataset cannot be refined (no image, no K): they are left out and named in the summary.
Optional: a Parquet trace (one row per object: tokens and depth per step, backend) and
before/after pictures (red = input, green = refined).
"""

from __future__ import annotations

import json
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..cliargs import positive_int
from ..errors import DataError
from ..geometry.box import Box3D
from ..geometry.camera import Camera
from ..geometry.project import truncated_envelope
from ..imagefile import read_rgb
from ..io.atomic import atomic_write_bytes, atomic_write_text
from ..io.convert import image_cam_offset, result_files, result_row_prediction
from ..io.kitti import box3d_to_kitti_fields, parse_label_line, read_text_lines
from ..io.omni3d import (
    Omni3DDataset,
    as_id,
    images_by_stem,
    load_omni3d,
    load_results,
    prediction_box,
    read_json,
    save_results,
)
from ..render import PAPER_CROP, CropSpec, crop_of
from .loop import RefineObject, RefineResult, refine_images

RED, GREEN = (0, 0, 255), (0, 255, 0)  # BGR, for the before/after pictures
KITTI_LOC = slice(11, 14)  # tokens of location x y z in a KITTI row


# ---------------------------------------------------------------- the dataset and its intrinsics


def default_intrinsics(width: int, height: int) -> np.ndarray:
    """The documented fallback K: f = max(H, W), principal point at the image centre."""
    f = float(max(width, height))
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def image_size_of(path: Path) -> tuple[int, int]:
    from PIL import Image

    try:
        with Image.open(path) as im:
            return im.size
    except OSError:
        raise DataError(path, None, "cannot read the image to get its size") from None


def load_dataset(path: str | Path, image_root: str | Path) -> tuple[Omni3DDataset, dict[int, str]]:
    """The dataset with the default K filled in where an image has none; {image_id: K source}."""
    raw = read_json(path)
    if not isinstance(raw, dict) or not isinstance(raw.get("images"), list):
        raise DataError(path, None, "not an Omni3D dataset JSON (needs 'images')")
    raw.setdefault("annotations", [])
    source = {}
    for i, im in enumerate(raw["images"]):
        if not isinstance(im, dict) or "id" not in im or "file_path" not in im:
            raise DataError(path, f"images[{i}]", "image record needs 'id' and 'file_path'")
        try:
            image_id = as_id(im["id"])
        except ValueError as e:
            raise DataError(path, f"images[{i}] (id {im['id']!r})", str(e)) from None
        if image_id in source:  # load_omni3d would say so too, after the default K is filled in
            raise DataError(
                path, f"images[{i}] (id {image_id})", f"duplicate id {image_id}: each image needs its own id"
            )
        source[image_id] = "dataset" if im.get("K") is not None else "default"
        if source[image_id] == "default":
            if "width" not in im or "height" not in im:
                im["width"], im["height"] = image_size_of(Path(image_root) / im["file_path"])
            im["K"] = default_intrinsics(int(im["width"]), int(im["height"])).tolist()
    if "default" not in source.values():
        return load_omni3d(path, image_root), source
    with tempfile.TemporaryDirectory() as tmp:
        filled = Path(tmp) / Path(path).name
        filled.write_text(json.dumps(raw))
        ds = load_omni3d(filled, image_root)
    ds.path = str(path)
    return ds, source


# ---------------------------------------------------------------- reading predictions


@dataclass
class KittiFile:
    """One result file: its raw rows, and for each the index of its prediction (None = passed through)."""

    stem: str
    rows: list[list[str]]
    pred_index: list[int | None]


@dataclass
class PredictionSet:
    format: str  # "omni3d" | "kitti"
    preds: list[dict]  # Omni3D results records (for KITTI: converted from the rows)
    records: list[str]  # where each prediction came from: "prediction[3]" / "000001.txt:2"
    kitti_files: list[KittiFile] = field(default_factory=list)
    other_frames: list[str] = field(default_factory=list)


def read_predictions(pred: str | Path, ds: Omni3DDataset) -> PredictionSet:
    """An Omni3D results JSON or a KITTI result folder, checked against the dataset's images."""
    pred = Path(pred)
    if pred.is_dir():
        return read_kitti_folder(pred, ds)
    preds, _ = load_results(pred)
    ids = set(ds.image_by_id())
    for i, p in enumerate(preds):
        if int(p["image_id"]) not in ids:
            raise DataError(pred, f"prediction[{i}]", f"image_id {p['image_id']} is not in the dataset {ds.path}")
    return PredictionSet("omni3d", preds, [f"prediction[{i}]" for i in range(len(preds))])


def read_kitti_folder(folder: Path, ds: Omni3DDataset) -> PredictionSet:
    by_stem = images_by_stem(ds)
    out = PredictionSet("kitti", [], [])
    for path in result_files(folder):
        image = by_stem.get(path.stem)
        if image is None:
            out.other_frames.append(path.stem)
            continue
        out.kitti_files.append(read_kitti_file(path, image, out))
    return out


def read_kitti_file(path: Path, image: dict, out: PredictionSet) -> KittiFile:
    kf = KittiFile(path.stem, [], [])
    lines = [ln for ln in read_text_lines(path) if ln.strip()]
    for lineno, line in enumerate(lines, start=1):
        obj = parse_label_line(line, path, lineno)
        kf.rows.append(line.split())
        if obj.is_dontcare:
            kf.pred_index.append(None)
            continue
        p = result_row_prediction(obj, image, path, lineno)
        kf.pred_index.append(len(out.preds))
        out.preds.append(p)
        out.records.append(f"{path.name}:{lineno}")
    return kf


# ---------------------------------------------------------------- building the objects


def prediction_box2d(pred: dict, box: Box3D, camera: Camera) -> np.ndarray:
    """The prediction's 2D box (xyxy, clipped to the image), else its clipped projected envelope."""
    x, y, w, h = (float(v) for v in pred.get("bbox", (0, 0, 0, 0)))
    if w > 1.0 and h > 1.0:
        clipped = camera.clip_box(np.array([x, y, x + w, y + h]))
        if clipped[2] - clipped[0] > 1.0 and clipped[3] - clipped[1] > 1.0:
            return clipped
    env = truncated_envelope(box, camera)
    if env is None or env[2] - env[0] <= 1.0 or env[3] - env[1] <= 1.0:
        raise ValueError("the prediction has no usable 2D box and its cuboid does not project into the image")
    return env


def dataset_name(ds: Omni3DDataset) -> str:
    """The sub-dataset's name (info.name, else the file's stem): the key of per-dataset calibrations."""
    return str((ds.info or {}).get("name") or Path(str(ds.path or "")).stem)


def objects_of_image(
    image: dict,
    rgb: np.ndarray,
    camera: Camera,
    preds: list[tuple[int, dict]],
    records: list[str],
    source: str,
    dataset: str = "",
    crop: CropSpec = PAPER_CROP,
) -> list[RefineObject]:
    """A RefineObject per prediction of one image, its crop transform set around its 2D box but the
    crop itself not built yet (`add_crops` builds it when the object enters a chunk, so memory does
    not grow with the boxes of one image); only non-GT fields of the prediction reach it (box,
    2D box, category, score)."""
    objs = []
    for i, p in preds:
        box = prediction_box(p)
        try:
            box2d = prediction_box2d(p, box, camera)
        except ValueError as e:
            raise DataError(source, records[i], str(e)) from None
        t = crop.around(box2d)
        score = p.get("score")
        objs.append(
            RefineObject(
                box,
                camera.K,
                None,
                t,
                box2d,
                p.get("category_name", ""),
                image_size=(camera.width, camera.height),
                score=None if score is None else float(score),
                dataset=dataset,
            )
        )
    return objs


# ---------------------------------------------------------------- writing


def refined_record(pred: dict, res: RefineResult, backend: str, k_source: str) -> dict:
    """The prediction with its refined box (center_cam, bbox3D, depth) and a `refine` entry."""
    out = dict(pred)
    out.update(
        center_cam=res.box.center.tolist(),
        bbox3D=res.box.corners().tolist(),
        depth=res.box.depth,
        refine={"backend": backend, "depth_in": res.depths[0], "tokens": res.tokens, "K": k_source},
    )
    return out


def write_kitti(folder: Path, ps: PredictionSet, results: list[RefineResult], ds: Omni3DDataset) -> int:
    """Rewrite each result file with the refined locations; returns the rows written."""
    by_stem = images_by_stem(ds)
    n = 0
    for kf in ps.kitti_files:
        delta = image_cam_offset(by_stem[kf.stem])
        lines = []
        for tokens, idx in zip(kf.rows, kf.pred_index):
            tokens = list(tokens)
            if idx is not None and results[idx].box.depth != results[idx].depths[0]:
                _, loc, _, _ = box3d_to_kitti_fields(results[idx].box, delta)
                tokens[KITTI_LOC] = [f"{v:.2f}" for v in loc]
            lines.append(" ".join(tokens) + "\n")
        atomic_write_text(folder / f"{kf.stem}.txt", "".join(lines))
        n += len(lines)
    return n


def write_trace(path: Path, ps: PredictionSet, results: list[RefineResult], backend: str, k_sources: list[str]) -> None:
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table(
        {
            "record": ps.records,
            "image_id": [int(p["image_id"]) for p in ps.preds],
            "category_name": [p.get("category_name", "") for p in ps.preds],
            "backend": [backend] * len(results),
            "K_source": k_sources,
            "depth_in": [r.depths[0] for r in results],
            "depth_out": [r.box.depth for r in results],
            "tokens": [r.tokens for r in results],
            "depths": [r.depths for r in results],
            "n_calls": [r.n_calls for r in results],
            "exit_step": [r.exit_step for r in results],
        }
    )
    buf = io.BytesIO()
    pq.write_table(table, buf)
    atomic_write_bytes(path, buf.getvalue())


def before_after(rgb: np.ndarray, camera: Camera, before: list[Box3D], after: list[Box3D]) -> np.ndarray:
    """The image (BGR) with input boxes in red and refined boxes in green (the paper's colours)."""
    from ..viz import Style, draw_box

    pic = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    for b in before:
        draw_box(pic, b, camera, Style(RED, thickness=3))
    for b in after:
        draw_box(pic, b, camera, Style(GREEN, thickness=1))
    cv2.putText(
        pic,
        "red: input   green: refined",
        (6, pic.shape[0] - 8),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.5,
        (255, 255, 255),
        1,
        cv2.LINE_AA,
    )
    return pic


# ---------------------------------------------------------------- the command


def refine_predictions(
    pred: str | Path,
    dataset: str | Path,
    image_root: str | Path,
    spec: str,
    out: str | Path,
    t_max: int = 2,
    trace: str | Path | None = None,
    viz: str | Path | None = None,
    threads: int = 2,
    chunk: int = 256,
    progress: bool = True,
) -> dict:
    """Read, refine (chunks of objects, one batched decide per step), write the same format. Peak
    memory is bounded by `chunk` crops whatever the boxes per image (benchmarks/memory.py)."""
    from tqdm import tqdm

    from .backends import make_decider

    decider = make_decider(spec, threads=threads)
    ds, k_source = load_dataset(dataset, image_root)
    ps = read_predictions(pred, ds)
    images_by_id = ds.image_by_id()
    by_image: dict[int, list[tuple[int, dict]]] = {}
    for i, p in enumerate(ps.preds):
        by_image.setdefault(int(p["image_id"]), []).append((i, p))

    def images():
        for image_id, preds in by_image.items():
            image = images_by_id[image_id]
            rgb = read_rgb(Path(image_root) / image["file_path"], image, str(dataset))
            objs = objects_of_image(
                image, rgb, ds.camera(image), preds, ps.records, str(pred), dataset_name(ds), crop_of(decider)
            )
            yield rgb, [(i, o) for (i, _), o in zip(preds, objs)]

    with tqdm(total=len(ps.preds), desc=f"refine [{decider.name}]", unit="obj", disable=not progress) as bar:
        results = refine_images(
            images(), decider, len(ps.preds), t_max, chunk=chunk, bar=bar
        )  # (closes on an error too)
    summary = write_outputs(ps, results, ds, k_source, decider.name, out, trace)
    if viz:
        summary["pictures"] = write_pictures(Path(viz), ps, results, ds, Path(image_root))
    return summary


def write_outputs(
    ps: PredictionSet,
    results: list[RefineResult],
    ds: Omni3DDataset,
    k_source: dict[int, str],
    backend: str,
    out: str | Path,
    trace: str | Path | None,
) -> dict:
    ks = [k_source[int(p["image_id"])] for p in ps.preds]
    if ps.format == "kitti":
        rows = write_kitti(Path(out), ps, results, ds)
    else:
        save_results([refined_record(p, r, backend, k) for p, r, k in zip(ps.preds, results, ks)], out)
        rows = len(ps.preds)
    if trace:
        write_trace(Path(trace), ps, results, backend, ks)
    moved = sum(1 for r in results if r.box.depth != r.depths[0])
    rel_moves = [abs(r.box.depth - r.depths[0]) / r.depths[0] for r in results if r.depths[0] > 0]
    return {
        "format": ps.format,
        "backend": backend,
        "objects": len(ps.preds),
        "moved": moved,
        "rows_written": rows,
        "files": len(ps.kitti_files),
        "other_frames": ps.other_frames,
        "default_K_images": sum(1 for v in k_source.values() if v == "default"),
        "mean_calls": float(np.mean([r.n_calls for r in results])) if results else 0.0,
        "first_tokens": dict(Counter(r.tokens[0] for r in results if r.tokens)),
        "median_rel_move": round(float(np.median(rel_moves)), 4) if rel_moves else 0.0,
    }


def write_pictures(
    folder: Path, ps: PredictionSet, results: list[RefineResult], ds: Omni3DDataset, image_root: Path
) -> int:
    images_by_id = ds.image_by_id()
    by_image: dict[int, list[int]] = {}
    for i, p in enumerate(ps.preds):
        by_image.setdefault(int(p["image_id"]), []).append(i)
    for image_id, idx in by_image.items():
        image = images_by_id[image_id]
        pic = before_after(
            read_rgb(image_root / image["file_path"]),
            ds.camera(image),
            [prediction_box(ps.preds[i]) for i in idx],
            [results[i].box for i in idx],
        )
        ok, buf = cv2.imencode(".png", pic)
        atomic_write_bytes(folder / f"{Path(image['file_path']).stem}_{image_id}.png", buf.tobytes())
    return len(by_image)


def add_refine(sub) -> None:
    r = sub.add_parser("refine", help="refine the depth of predicted 3D boxes (Omni3D results JSON or KITTI folder)")
    r.add_argument("--pred", type=Path, required=True, help="Omni3D results JSON, or a KITTI result folder")
    r.add_argument("--dataset", type=Path, required=True, help="Omni3D dataset JSON with the images (and their K)")
    r.add_argument("--image-root", type=Path, required=True)
    r.add_argument("--model", required=True, help="model path (.onnx, .pt, run folder) or backend name")
    r.add_argument("--t-max", type=positive_int, default=2)
    r.add_argument("--out", type=Path, required=True, help="results JSON (Omni3D input) or folder (KITTI input)")
    r.add_argument("--trace", type=Path, help="Parquet: per object tokens and depth per step")
    r.add_argument("--viz", type=Path, help="folder for before/after pictures (red = input, green = refined)")
    r.add_argument("--threads", type=positive_int, default=2)
    r.set_defaults(func=run_refine_cli)


def run_refine_cli(args) -> str:
    if args.pred.is_dir() == (args.out.suffix == ".json"):
        raise DataError(
            args.out, None, "--out must be a folder for a KITTI --pred folder and a .json file for a results JSON"
        )
    s = refine_predictions(
        args.pred, args.dataset, args.image_root, args.model, args.out, args.t_max, args.trace, args.viz, args.threads
    )
    other = (
        f", {len(s['other_frames'])} result files of frames not in the dataset left out ({' '.join(s['other_frames'])})"
        if s["other_frames"]
        else ""
    )
    return (
        f"refine [{s['backend']}]: {s['objects']} objects ({s['moved']} moved, {s['mean_calls']:.2f} calls each), "
        f"{s['rows_written']} rows written{other} -> {args.out}"
    )
