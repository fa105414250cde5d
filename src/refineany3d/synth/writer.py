"""Generate the synthetic benchmark in the Omni3D release layout.

    ROOT/Omni3D/<Name>_<split>.json          Name in SynthStreet, SynthRoom, SynthTabletop
    ROOT/<Name>/<split>/image/<image_id>.jpg file_path in the JSON, relative to ROOT
    ROOT/<Name>/<split>/depth/<image_id>.png metric depth, uint16, metres = value / 256, 0 = none
    ROOT/synth_stats.json                    IoU(tight, proj) distribution, geometric-fit bias

Splits per sub-dataset: train, val, test; test_novel (the test images that show a novel
category, novel annotations only, as OVMono3D's *_test_novel.json); test_cam<s> for each
novel-camera scale s (the first N test scenes re-rendered with K_s = diag(s, s, 1) K at
round(s W) x round(s H)).

Ids: dataset_id = 100 (r + 1) + code (r = regime index; code train 0, val 1, test 2, test_cam
3 + scale index; test_novel keeps the test id 100 (r + 1) + 2), image id = dataset_id * 10^6 +
scene index, annotation id = image id * 100 + object index. All unique across files.

Determinism: scene i of split S of regime r is drawn from SeedSequence([seed, r, code(S), i]),
so any worker count writes the same bytes; PNG/JPEG encoding is deterministic.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import re
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from ..categories import categories_json
from ..io.atomic import atomic_write_bytes, atomic_write_json, remove_temp_files
from ..io.omni3d import Omni3DDataset, save_omni3d
from .annotate import annotate
from .catalog import REGIMES, base_names, novel_names
from .layout import sample_scene
from .presets import SPLIT_CODE, SPLITS, Preset, SynthError, scale_tag
from .render import render
from .stats import dataset_stats

NAMES = {"street": "SynthStreet", "room": "SynthRoom", "tabletop": "SynthTabletop"}
SOURCES = {
    "street": "KITTI/nuScenes-like street",
    "room": "SUN RGB-D/ARKitScenes-like room",
    "tabletop": "Objectron-like tabletop",
}
VERSION = "1.0"
DEPTH_SCALE = 256.0  # depth PNG value = round(metres * 256); 0 = no surface or >= 256 m
URL = "docs/synthetic.md (refineany3d synth)"


@dataclass(frozen=True)
class Task:
    """One image to render: which scene, through which camera, written where."""

    regime: str
    split: str  # file split: train, val, test, test_cam0.5, ...
    scene_split: str  # split whose seed the scene comes from (test for the novel-camera files)
    index: int
    dataset_id: int
    scale: float
    width: int
    height: int
    seed: int
    root: str
    image_format: str
    jpeg_quality: int

    @property
    def image_id(self) -> int:
        return self.dataset_id * 1_000_000 + self.index

    def rel_path(self, kind: str) -> str:
        ext = self.image_format if kind == "image" else "png"
        return f"{NAMES[self.regime]}/{self.split}/{kind}/{self.image_id}.{ext}"


def scene_seed(seed: int, regime: str, split: str, index: int) -> np.random.Generator:
    """The generator of scene `index` of a split: independent of the order or process it runs in."""
    return np.random.default_rng(np.random.SeedSequence([seed, REGIMES.index(regime), SPLIT_CODE[split], index]))


def dataset_id(regime: str, code: int) -> int:
    """100 (regime index + 1) + code (train 0, val 1, test 2, novel camera 3 + k)."""
    return 100 * (REGIMES.index(regime) + 1) + code


def encode_image(img: np.ndarray, fmt: str, quality: int) -> bytes:
    """JPEG (quality) or PNG bytes of a BGR image; both encoders are deterministic."""
    if fmt == "jpg":
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    else:
        ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise SynthError(f"cannot encode an image as {fmt}")
    return buf.tobytes()


def encode_depth(depth: np.ndarray) -> bytes:
    """uint16 PNG, value = round(z * 256) (z = camera-frame depth in metres), 0 = none / >= 256 m."""
    q = np.round(depth.astype(np.float64) * DEPTH_SCALE)
    q = np.where((q > 0) & (q < 65536), q, 0).astype(np.uint16)
    ok, buf = cv2.imencode(
        ".png", q, [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
    )
    if not ok:
        raise SynthError("cannot encode a depth map")
    return buf.tobytes()


def decode_depth(path: str | Path) -> np.ndarray:
    """Depth map (H, W) float32 metres from a synth depth PNG (0 = no surface)."""
    q = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if q is None or q.dtype != np.uint16:
        raise SynthError(f"{path}: not a 16-bit depth PNG")
    return (q.astype(np.float32) / DEPTH_SCALE).astype(np.float32)


def render_task(task: Task) -> tuple[dict, list[dict]]:
    """Sample the scene, render it (rescaled camera for novel-camera files), write image + depth,
    and return the image record and its annotations (ids filled in)."""
    scene = sample_scene(
        task.regime,
        scene_seed(task.seed, task.regime, task.scene_split, task.index),
        task.width,
        task.height,
        allow_novel=task.scene_split != "train",
    )
    cam = scene.camera if task.scale == 1.0 else scene.camera.scaled(task.scale)
    frame = render(scene, cam)
    root = Path(task.root)
    atomic_write_bytes(root / task.rel_path("image"), encode_image(frame.image, task.image_format, task.jpeg_quality))
    atomic_write_bytes(root / task.rel_path("depth"), encode_depth(frame.depth))
    image = {
        "id": task.image_id,
        "dataset_id": task.dataset_id,
        "width": cam.width,
        "height": cam.height,
        "file_path": task.rel_path("image"),
        "K": cam.K.tolist(),
        "src_90_rotate": 0,
        "src_flagged": False,
        "depth_path": task.rel_path("depth"),
        "scene_index": task.index,
        "camera_scale": task.scale,
        "hidden_objects_dropped": scene.hidden_dropped,
    }
    anns = annotate(scene, cam, frame)
    for k, ann in enumerate(anns):
        ann.update(id=task.image_id * 100 + k, image_id=task.image_id, dataset_id=task.dataset_id)
    return image, anns


def plan(preset: Preset, seed: int, root: Path, regimes: tuple[str, ...]) -> list[Task]:
    """Every image of every file, in file order (regime, split, index)."""
    tasks = []
    sizes = preset.split_sizes()
    common = dict(
        width=preset.width,
        height=preset.height,
        seed=seed,
        root=str(root),
        image_format=preset.image_format,
        jpeg_quality=preset.jpeg_quality,
    )
    for regime in regimes:
        for split in SPLITS:
            did = dataset_id(regime, SPLIT_CODE[split])
            tasks += [Task(regime, split, split, i, did, 1.0, **common) for i in range(sizes[split])]
        for k, s in enumerate(preset.novel_camera_scales):
            did = dataset_id(regime, 3 + k)
            tasks += [
                Task(regime, f"test_{scale_tag(s)}", "test", i, did, float(s), **common)
                for i in range(preset.novel_camera_count())
            ]
    return tasks


def _worker_init() -> None:
    cv2.setNumThreads(1)


def run_tasks(tasks: list[Task], workers: int, progress: bool) -> list[tuple[dict, list[dict]]]:
    """Render all tasks (in order), in `workers` spawned processes (they load the kernels the
    warm-up compiled from numba's cache)."""
    bar = tqdm(total=len(tasks), desc="synth", unit="img", disable=not progress, smoothing=0.1)
    results = []
    if workers <= 1 or len(tasks) < 2:
        for t in tasks:
            results.append(render_task(t))
            bar.update()
    else:
        ctx = mp.get_context("spawn")  # fork can deadlock on OpenCV's thread pool
        with ctx.Pool(workers, initializer=_worker_init) as pool:
            for r in pool.imap(render_task, tasks, chunksize=2):
                results.append(r)
                bar.update()
    bar.close()
    return results


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels once, before the workers start."""
    scene = sample_scene("tabletop", np.random.default_rng(0), 32, 24, allow_novel=True)
    frame = render(scene)
    annotate(scene, scene.camera, frame)


@dataclass
class SynthSummary:
    root: str
    files: dict[str, dict] = field(default_factory=dict)  # JSON path -> {images, annotations}
    n_rendered: int = 0
    seconds: float = 0.0
    removed_stale: int = 0
    stats: dict = field(default_factory=dict)

    def line(self) -> str:
        n_ann = sum(f["annotations"] for p, f in self.files.items() if not p.endswith("_test_novel.json"))
        rate = self.n_rendered / self.seconds if self.seconds > 0 else 0.0
        stale = f", {self.removed_stale} stale files of an earlier run removed" if self.removed_stale else ""
        return (
            f"synth: {self.n_rendered} images rendered ({rate:.1f} img/s), {len(self.files)} JSON files, "
            f"{n_ann} annotations (test_novel files not counted again){stale} -> {self.root}"
        )


def check_output(root: Path) -> None:
    """Create root and prove it is writable, or raise SynthError naming it."""
    try:
        root.mkdir(parents=True, exist_ok=True)
        probe = root / f".synth_write_test_{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise SynthError(f"output folder {root} is not writable: {e.strerror or e}") from None


def generate(
    root: str | Path,
    preset: Preset,
    seed: int = 0,
    workers: int = 2,
    regimes: tuple[str, ...] = REGIMES,
    progress: bool = True,
) -> SynthSummary:
    """Render every split of every regime under root and write the Omni3D JSONs (see module doc)."""
    root = Path(root)
    unknown = [r for r in regimes if r not in REGIMES]
    if unknown:
        raise SynthError(f"unknown regimes {unknown}; known: {', '.join(REGIMES)}")
    if workers < 1:
        raise SynthError(f"workers must be >= 1, got {workers}")
    check_output(root)
    warm_up()
    tasks = plan(preset, seed, root, tuple(regimes))
    t0 = time.perf_counter()
    try:
        results = run_tasks(tasks, workers, progress)
    except BaseException:  # Ctrl-C or a failed worker: the pool terminated its processes mid-write
        remove_temp_files(root)  # their atomic writes' temp files; finished images stay
        raise
    summary = SynthSummary(str(root), n_rendered=len(tasks), seconds=time.perf_counter() - t0)
    datasets = assemble(tasks, results, preset, seed, tuple(regimes))
    for name, ds in datasets.items():
        path = root / "Omni3D" / f"{name}.json"
        save_omni3d(ds, path)
        summary.files[str(path)] = {"images": len(ds.images), "annotations": len(ds.annotations)}
    summary.removed_stale = remove_stale(root, tasks, regimes)
    summary.stats = dataset_stats(datasets)
    atomic_write_json(root / "synth_stats.json", {"preset": asdict(preset), "seed": seed, **summary.stats}, indent=1)
    return summary


def file_plan(preset: Preset, regimes) -> list[tuple[str, str, int]]:
    """(regime, split, dataset_id) of every JSON file of a run (written even when empty)."""
    out = []
    for regime in regimes:
        out += [(regime, split, dataset_id(regime, SPLIT_CODE[split])) for split in SPLITS]
        out += [
            (regime, f"test_{scale_tag(s)}", dataset_id(regime, 3 + k))
            for k, s in enumerate(preset.novel_camera_scales)
        ]
    return out


def assemble(tasks: list[Task], results, preset: Preset, seed: int, regimes) -> dict[str, Omni3DDataset]:
    """One dataset per planned file (images in task order), plus the derived test_novel files."""
    out = {
        f"{NAMES[r]}_{split}": empty_dataset(r, split, did, preset, seed)
        for r, split, did in file_plan(preset, regimes)
    }
    for task, (image, anns) in zip(tasks, results):
        ds = out[f"{NAMES[task.regime]}_{task.split}"]
        ds.images.append(image)
        ds.annotations.extend(anns)
    for regime in regimes:
        out[f"{NAMES[regime]}_test_novel"] = novel_subset(out[f"{NAMES[regime]}_test"], regime, preset, seed)
    return out


def empty_dataset(regime: str, split: str, did: int, preset: Preset, seed: int) -> Omni3DDataset:
    """A file with its info, categories (no novel ones in train) and the `synth` provenance key."""
    names = base_names(regime) + ([] if split == "train" else novel_names(regime))
    info = {"id": did, "source": NAMES[regime], "name": NAMES[regime], "split": split, "version": VERSION, "url": URL}
    extra = {
        "synth": {
            "regime": regime,
            "description": SOURCES[regime],
            "preset": preset.name,
            "seed": seed,
            "novel_categories": novel_names(regime),
            "depth": {
                "path_key": "depth_path",
                "format": "png uint16",
                "scale": DEPTH_SCALE,
                "unit": "metres = value / scale, camera-frame z",
                "zero": "no surface",
            },
        }
    }
    return Omni3DDataset(info, [], categories_json(names), [], extra=extra)


def novel_subset(test: Omni3DDataset, regime: str, preset: Preset, seed: int) -> Omni3DDataset:
    """OVMono3D-style *_test_novel: test images with a novel object, novel annotations only."""
    novel = set(novel_names(regime))
    anns = [a for a in test.annotations if a["category_name"] in novel]
    keep = {a["image_id"] for a in anns}
    ds = empty_dataset(regime, "test_novel", test.info["id"], preset, seed)
    ds.categories = categories_json(sorted(novel))
    ds.images = [im for im in test.images if im["id"] in keep]
    ds.annotations = anns
    return ds


STALE_NAME = re.compile(r"^\d+\.(jpg|png)$")


def remove_stale(root: Path, tasks: list[Task], regimes) -> int:
    """Delete image/depth files of an earlier run in this run's own split folders that no JSON of
    this run references (same naming pattern only); returns how many were removed."""
    wanted = {str(root / t.rel_path(k)) for t in tasks for k in ("image", "depth")}
    removed = 0
    for regime in regimes:
        base = root / NAMES[regime]
        if not base.is_dir():
            continue
        for kind_dir in base.glob("*/*"):
            if kind_dir.name not in ("image", "depth") or not kind_dir.is_dir():
                continue
            for f in kind_dir.iterdir():
                if STALE_NAME.match(f.name) and str(f) not in wanted:
                    f.unlink()
                    removed += 1
    return removed
