"""The scene-aware decision CNN (stages `scene_samples`, `train_scenecnn`; issue 12, item 4 first half).

The detector-box CNN (experiments.detbox) sees the picture and the camera, but not the scene, and
the picture cannot separate a box too large from one too close. The scene fusion (refine.fusion)
can: the ground plane fitted from the image's other boxes gives a depth that no size error
touches, and fusing it alone gains AP3D. This model gets both: the same detector-box states and
best-IoU labels, each with the scene opinions of its object (refineany3d.decision.scene: the
fusion's depth, the two ground depths and their sds, the detector's Laplace scale, the fit's
consistency), computed from the cross-fitted detector boxes of its image under the val-fitted
fusion calibration (`models/fusion.json`, stage calibrate_fusion), exactly as the backend computes
them at inference. The paper's slot samples (perturbed GT, no detector, no scene) are mixed in
with "no scene" (zeros), so the model keeps its image-only behaviour where no scene exists
(Refine3D). The calibration is stored in the model, so `decision_scene.onnx` is self-contained.

Still the CPU STAND-IN for the VLM. Only train-split GT is read (through the detector-box labels);
the fusion calibration was fitted on val, never on test.

    python -m stages.scene_samples --crossfit data/crossfit --detbox data/detbox --fusion models/fusion.json \
        --out data/scenecnn
    python -m stages.train_scenecnn --samples data/samples.parquet --crops data/crops --scene data/scenecnn \
        --detbox data/detbox --fusion models/fusion.json --model models/decision_scene \
        --onnx models/decision_scene.onnx --metrics metrics/scenecnn.json
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import DataError
from ..io.atomic import atomic_write_json
from .common import TestSet

MODEL_NAME = "decision-cnn with scene inputs, trained on detector boxes (stand-in for the VLM)"
SAMPLE_ID = re.compile(r"^det(\d+)_\d+$")  # experiments.detbox.state_row: det<prediction index>_<state>


def image_scenes(test: TestSet, image_id: int, items: list[tuple[int, dict]], fusion) -> dict[int, np.ndarray]:
    """{prediction index: raw scene vector} of ONE image's predictions (all of them fit the plane,
    as at inference); a prediction without a score or usable 2D box gets the "no scene" vector."""
    from types import SimpleNamespace

    from ..decision.scene import unavailable
    from ..io.omni3d import prediction_box
    from ..refine.backends.cnn import object_scenes
    from ..refine.predictions import prediction_box2d

    cam = test.camera(image_id)
    objs = []
    for i, p in items:
        box = prediction_box(p)
        try:
            box2d = prediction_box2d(p, box, cam)
        except ValueError:
            continue
        cat = str(p.get("category_name", ""))
        size, score = (cam.width, cam.height), None if p.get("score") is None else float(p["score"])
        objs.append(SimpleNamespace(index=i, box=box, box2d=box2d, K=cam.K, image_size=size, score=score, category=cat))
    out = {i: unavailable() for i, _ in items}
    out.update({o.index: raw for o, raw in object_scenes(fusion.for_dataset(test.name_of(test.owner[image_id])), objs)})
    return out


def prediction_scenes(test: TestSet, preds: list[dict], fusion, progress: bool = True) -> dict[int, np.ndarray]:
    """{prediction index: raw scene vector} of every prediction, image by image."""
    from tqdm import tqdm

    by_image: dict[int, list[tuple[int, dict]]] = {}
    for i, p in enumerate(preds):
        by_image.setdefault(int(p["image_id"]), []).append((i, p))
    out: dict[int, np.ndarray] = {}
    for image_id, items in tqdm(by_image.items(), desc="scene fits", unit="img", disable=not progress):
        out.update(image_scenes(test, image_id, items, fusion))
    return out


def prediction_index(path: Path, row: int, sample_id: str) -> int:
    m = SAMPLE_ID.match(str(sample_id))
    if m is None:
        raise DataError(path, f"row {row}", f"sample_id {sample_id!r} is not a detector-box state (det<i>_<k>)")
    return int(m.group(1))


def build_scene_samples(
    train_files: list[Path],
    image_root: Path,
    crossfit_dir: Path,
    detbox_dir: Path,
    fusion_path: Path,
    out: Path,
    progress: bool = True,
) -> dict:
    """data/detbox/samples.parquet + a `scene` column (raw scene vector of each state's object) ->
    out/samples.parquet (the crops stay in data/detbox/crops); the summary. Rows in = rows out."""
    from ..io.tables import write_parquet
    from ..refine.fusion import FusionModel
    from .closed_set import load_predictions

    src = Path(detbox_dir) / "samples.parquet"
    if not src.is_file():
        raise DataError(src, None, "detector-box samples not found (run the detbox_samples stage)")
    train = TestSet.load(train_files, image_root)
    preds = load_predictions(train, Path(crossfit_dir))
    scenes = prediction_scenes(train, preds, FusionModel.load(fusion_path), progress)
    table = pq.read_table(src)
    ids = table.column("sample_id").to_pylist()
    raws = []
    for row, sid in enumerate(ids):
        i = prediction_index(src, row, sid)
        if i not in scenes:
            raise DataError(src, f"row {row}", f"prediction {i} is not among the {len(preds)} crossfit predictions")
        raws.append([float(v) for v in scenes[i]])
    table = table.append_column("scene", pa.array(raws, type=pa.list_(pa.float64())))
    write_parquet(table, Path(out) / "samples.parquet")
    return summarize_scenes(table)


def summarize_scenes(table: pa.Table) -> dict:
    """Rows, the share with a scene and with each ground opinion, and how often the fusion's opinion
    points the way of the state's best-IoU label (detector states; a check of what the input carries)."""
    from ..decision.scene import relative_scene

    raw = np.asarray(table.column("scene").to_pylist(), dtype=np.float64)  # (N, F)
    depth = np.asarray(table.column("depth").to_pylist())
    label = np.asarray(table.column("target_direction").to_pylist())
    det = np.asarray(table.column("start").to_pylist()) == "detector"
    fused = np.array([relative_scene(r, d)[1] for r, d in zip(raw, depth)])
    moving = det & (label != 0) & (raw[:, 0] > 0)
    # direction -1 = closer = the depth should shrink = fused_log_diff < 0
    agree = float(np.mean(np.sign(fused[moving]) == label[moving])) if moving.any() else None
    return {
        "rows": len(table),
        "scene_available": round(float(raw[:, 0].mean()), 4) if len(raw) else 0.0,
        "row_available": round(float(raw[:, 3].mean()), 4) if len(raw) else 0.0,
        "center_available": round(float(raw[:, 6].mean()), 4) if len(raw) else 0.0,
        "detector_states_moving_label": int(moving.sum()),
        "fused_direction_agrees_with_label": None if agree is None else round(100 * agree, 2),
    }


def read_scene_samples(scene_dir: Path, detbox_crops: Path):
    """The scene samples (stage scene_samples) as a SampleTable with its scene column; crops from
    the detector-box folder. A DataError when the table has no scene column."""
    from ..decision.data import read_samples

    path = Path(scene_dir) / "samples.parquet"
    table = read_samples(path, detbox_crops)
    if table.scene is None:
        raise DataError(path, None, "no scene column (run the scene_samples stage)")
    return table


def train_scenecnn(
    params,
    samples: Path,
    crops: Path,
    scene_dir: Path,
    detbox_crops: Path,
    fusion_path: Path,
    model_dir: Path,
    onnx_out: Path,
    metrics_out: Path,
    progress: bool = True,
) -> dict:
    """The detector-box recipe with decision.scene on (the scene samples mixed in) -> train -> ONNX
    (with the fusion calibration in its metadata) -> metrics_out."""
    from ..decision.export import export_decision
    from ..refine.fusion import FusionModel
    from .detbox import fit_detbox

    extra = read_scene_samples(scene_dir, detbox_crops)
    fusion = FusionModel.load(fusion_path)
    run = fit_detbox(params, samples, crops, extra, model_dir, progress, fusion=fusion.to_json())
    exp = export_decision(params.export, model_dir, samples, onnx_out, None, model_dir / "export.json", crops)
    best = {k: run["best"][k] for k in ("epoch", "DirAcc", "FullAcc")}
    record = {
        "model": MODEL_NAME,
        "epochs": run["epochs"],
        "share": run["share"],
        "label_margin": params.detbox.label_margin,
        "scene_rows": len(extra),
        "fusion": str(fusion_path),
        "parameters": run["parameters"],
        "train": {"best": best, "seconds": run["seconds"], "samples": run["train"], "extra": run.get("extra")},
        "export": {"parity": exp["parity"], "float": {k: exp["float"][k] for k in ("DirAcc", "FullAcc")}},
        "note": "validation = the twins' held-out perturbed-GT objects (no scene there); scene rows are train only",
    }
    atomic_write_json(metrics_out, record, indent=1)
    return record


__all__ = [
    "MODEL_NAME",
    "build_scene_samples",
    "image_scenes",
    "prediction_scenes",
    "read_scene_samples",
    "train_scenecnn",
]
