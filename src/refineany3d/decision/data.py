"""Training data of the decision model: the perturbation samples (`data/samples.parquet` + the
fixed crops in `data/crops/`, stage `perturb`), rendered ON THE FLY with the shared render
function, exactly as the refinement loop renders a box at inference:

    crop (JPEG, 336x336) -> [augment the crop] -> render_sample(crop, transform, box, K)
    -> [mirror] -> downscale to input_size (model.preprocess)

Targets are the VLM's: target_direction (-1/0/1) and target_magnitude (-1 = none for ok, 0/1/2).
The validation split holds out whole annotations (all 9 slots of an object land on one side),
chosen by a seeded hash of ann_id, so no object is seen in both.

Augmentations (all before the wireframe is drawn, except the mirror, so the wireframe always
stays the crisp green line the loop draws): a fresh r drawn in the sample's own slot every time
(same target action, so one stored sample stands for its whole slot range), crop jitter (zoom/shift the fixed crop
with the
crop transform updated to match, black padding as `crop_image` pads), a down-and-up resample
(low-resolution objects), brightness/contrast/saturation jitter, and a left-right mirror of the
rendered sample.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import torch

from ..actions import SLOTS, sample_ratio
from ..config import DecisionAugmentConfig, PerturbConfig
from ..errors import DataError
from ..geometry.box import Box3D
from ..render import CropTransform, render_sample, wireframe_extent
from .context import context_vector, mirror_context
from .model import preprocess
from .scene import relative_scene

MIN_WIREFRAME_PX = PerturbConfig().min_wireframe_px
REQUIRED_COLUMNS = (
    "sample_id",
    "ann_id",
    "slot",
    "r",
    "target_direction",
    "target_magnitude",
    "crop_path",
    "crop_x0",
    "crop_y0",
    "crop_scale",
    "crop_size",
    "K",
    "center_cam",
    "dimensions",
    "R_cam",
    "split",
)


@dataclass
class SampleTable:
    """The columns of samples.parquet the model needs, as numpy arrays of one length N."""

    sample_id: np.ndarray  # (N,) str
    ann_id: np.ndarray  # (N,) int64
    slot: np.ndarray  # (N,) int
    r: np.ndarray  # (N,) the drawn shift ratio: depth = GT depth + r * s_obj
    direction: np.ndarray  # (N,) int in -1..1
    magnitude: np.ndarray  # (N,) int in -1..2
    crop_path: np.ndarray  # (N,) str, resolved against root
    crop: np.ndarray  # (N, 4) x0, y0, scale, size
    K: np.ndarray  # (N, 9)
    center: np.ndarray  # (N, 3) the perturbed box centre
    dims: np.ndarray  # (N, 3)
    R: np.ndarray  # (N, 9)
    split: np.ndarray  # (N,) str
    root: Path
    source: str = "<memory>"
    scene: np.ndarray | None = None  # (N, F) raw scene vectors (decision.scene; None = no row has one)

    def __len__(self) -> int:
        return len(self.ann_id)

    def subset(self, idx: np.ndarray) -> SampleTable:
        arrays = {k: v[idx] for k, v in vars(self).items() if isinstance(v, np.ndarray)}
        return SampleTable(**arrays, root=self.root, source=self.source)

    def transform(self, i: int) -> CropTransform:
        x0, y0, s, size = self.crop[i]
        return CropTransform(float(x0), float(y0), float(s), int(size))

    def box(self, i: int) -> Box3D:
        return Box3D(self.center[i], self.dims[i], self.R[i])

    def gt_box(self, i: int) -> Box3D:
        """The unperturbed box: the sample's box moved back along its ray by r * s_obj."""
        box = self.box(i)
        return box.with_depth(box.depth - self.r[i] * box.s_obj)

    def scene_raw(self, i: int) -> np.ndarray | None:
        """Sample i's raw scene vector (refineany3d.decision.scene), None when it has none."""
        return None if self.scene is None else self.scene[i]

    def crop_file(self, i: int) -> Path:
        p = Path(self.crop_path[i])
        return p if p.is_absolute() else self.root / p


def read_samples(
    path: str | Path, crops_root: str | Path | None = None, splits: list[str] | None = None
) -> SampleTable:
    """Read samples.parquet (rows of the given dataset splits). Crop paths are relative to the
    crops folder (the perturb stage's `<shard>/<ann_id>.jpg`), default: `crops/` beside the parquet."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, None, "samples table not found (run the perturb stage)")
    t = pq.read_table(path)
    missing = [c for c in REQUIRED_COLUMNS if c not in t.column_names]
    if missing:
        raise DataError(path, None, f"samples table lacks columns {missing}")
    col = {c: t.column(c).to_pylist() for c in REQUIRED_COLUMNS}
    table = SampleTable(
        np.asarray(col["sample_id"], dtype=object),
        np.asarray(col["ann_id"], dtype=np.int64),
        np.asarray(col["slot"], dtype=np.int64),
        np.asarray(col["r"], dtype=np.float64),
        np.asarray(col["target_direction"], dtype=np.int64),
        np.asarray(col["target_magnitude"], dtype=np.int64),
        np.asarray(col["crop_path"], dtype=object),
        np.stack([np.asarray(col[k], dtype=np.float64) for k in ("crop_x0", "crop_y0", "crop_scale", "crop_size")], 1)
        if len(t)
        else np.zeros((0, 4)),
        _matrix(col["K"], 9),
        _matrix(col["center_cam"], 3),
        _matrix(col["dimensions"], 3),
        _matrix(col["R_cam"], 9),
        np.asarray(col["split"], dtype=object),
        Path(crops_root) if crops_root else path.parent / "crops",
        str(path),
        _scene_column(t),
    )
    check_targets(table)
    if splits is not None:
        table = table.subset(np.isin(table.split, list(splits)))
    return table


def concat_tables(base: SampleTable, extra: SampleTable) -> SampleTable:
    """base's rows, then extra's (another samples table, e.g. real annotations' samples): extra's crop
    paths made absolute (they belong to its own crops folder) and its ann ids shifted past base's,
    so an object of one source never shares an id (and a train / val side) with one of the other."""
    shift = int(base.ann_id.max()) + 1 if len(base) else 0
    moved = extra.subset(np.arange(len(extra)))
    moved.crop_path = np.asarray([str(extra.crop_file(i).absolute()) for i in range(len(extra))], dtype=object)
    moved.ann_id = extra.ann_id + shift
    base, moved = with_scene(base, moved)
    arrays = {k: np.concatenate([v, getattr(moved, k)]) for k, v in vars(base).items() if isinstance(v, np.ndarray)}
    return SampleTable(**arrays, root=base.root, source=f"{base.source} + {extra.source}")


def with_scene(a: SampleTable, b: SampleTable) -> tuple[SampleTable, SampleTable]:
    """Both tables with a scene column when either has one (rows without a scene: zeros = unavailable)."""
    if (a.scene is None) == (b.scene is None):
        return a, b
    width = (a.scene if a.scene is not None else b.scene).shape[1]
    fill = lambda t: t if t.scene is not None else replace(t, scene=np.zeros((len(t), width)))  # noqa: E731
    return fill(a), fill(b)


def _scene_column(t) -> np.ndarray | None:
    """The optional `scene` list column (detector-box samples with scene inputs), else None."""
    if "scene" not in t.column_names:
        return None
    from .scene import SCENE_FEATURES

    return _matrix(t.column("scene").to_pylist(), len(SCENE_FEATURES))


def _matrix(values: list, width: int) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).reshape(-1, width)


def check_targets(t: SampleTable) -> None:
    """Every target must be a valid action: ok has magnitude -1, closer/farther a magnitude 0..2."""
    ok = t.direction == 0
    bad = ~np.isin(t.direction, (-1, 0, 1)) | (ok & (t.magnitude != -1)) | (~ok & ~np.isin(t.magnitude, (0, 1, 2)))
    if bad.any():
        i = int(np.nonzero(bad)[0][0])
        raise DataError(
            t.source,
            f"sample {t.sample_id[i]}",
            f"invalid target direction {t.direction[i]} / magnitude {t.magnitude[i]} ({int(bad.sum())} rows)",
        )


def split_by_annotation(ann_id: np.ndarray, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Row indices (train, val): an annotation is in val when hash(seed, ann_id) < val_fraction."""
    uniq = np.unique(ann_id)
    h = np.array([int(hashlib.sha1(f"{seed}:{a}".encode()).hexdigest()[:8], 16) / 0xFFFFFFFF for a in uniq])
    val_ids = uniq[h < val_fraction]
    if len(uniq) >= 2 and len(val_ids) == 0:
        val_ids = uniq[np.argsort(h)[:1]]  # a tiny table still gets one validation object
    is_val = np.isin(ann_id, val_ids)
    return np.nonzero(~is_val)[0], np.nonzero(is_val)[0]


def load_crop(path: Path, size: int) -> np.ndarray:
    """The stored crop as RGB uint8 (size, size, 3); DataError naming the file when unreadable."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise DataError(path, None, "cannot read the sample's crop image")
    if img.shape[:2] != (size, size):
        raise DataError(path, None, f"crop is {img.shape[1]}x{img.shape[0]}, the sample says {size}x{size}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def jitter_crop(
    crop: np.ndarray, t: CropTransform, rng: np.random.Generator, amount: float
) -> tuple[np.ndarray, CropTransform]:
    """Zoom by exp(U(-a, a)) about the centre and shift by U(-a, a) * size: the warped crop and
    the matching transform (image px -> new crop px), as if the crop box had been drawn off."""
    z = float(np.exp(rng.uniform(-amount, amount)))
    dx, dy = rng.uniform(-amount, amount, size=2) * t.size
    c = t.size / 2.0
    A = np.array([[z, 0.0, (1 - z) * c + dx], [0.0, z, (1 - z) * c + dy]])  # old crop px -> new crop px
    warped = cv2.warpAffine(
        crop, A, (t.size, t.size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0)
    )
    new = CropTransform(
        t.x0 + c / t.scale - (c + dx) / (z * t.scale),
        t.y0 + c / t.scale - (c + dy) / (z * t.scale),
        z * t.scale,
        t.size,
    )
    return warped, new


def degrade(crop: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Down-and-up resample by 2..4x: the look of a small object upscaled into the crop."""
    f = rng.uniform(2.0, 4.0)
    s = crop.shape[0]
    small = cv2.resize(crop, (max(8, int(s / f)), max(8, int(s / f))), interpolation=cv2.INTER_AREA)
    return cv2.resize(small, (s, s), interpolation=cv2.INTER_LINEAR)


def add_noise(crop: np.ndarray, rng: np.random.Generator, max_sd: float) -> np.ndarray:
    """Gaussian pixel noise of sd U(0, max_sd) x 255 (uint8, saturating): a real sensor's grain."""
    sd = rng.uniform(0.0, max_sd) * 255.0
    return np.clip(crop.astype(np.float32) + rng.normal(0.0, sd, crop.shape), 0, 255).astype(np.uint8)


def jpeg_roundtrip(crop: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Encode and decode as JPEG at quality U(20, 80): the blocking and ringing of real photos."""
    ok, buf = cv2.imencode(".jpg", crop, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(20, 81))])
    return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if ok else crop


def color_jitter(crop: np.ndarray, rng: np.random.Generator, amount: float) -> np.ndarray:
    """Saturation, contrast (about the mean) and brightness scaled by U(1 - a, 1 + a) each (uint8, saturating)."""
    sat, con, bri = rng.uniform(1 - amount, 1 + amount, size=3)
    gray = cv2.cvtColor(cv2.cvtColor(crop, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB)
    x = cv2.addWeighted(crop, sat, gray, 1.0 - sat, 0.0)
    mean = float(np.mean(cv2.mean(x)[:3]))
    return cv2.addWeighted(x, con * bri, x, 0.0, (1.0 - con) * mean * bri)


def redraw_box(t: SampleTable, i: int, rng: np.random.Generator, min_px: float = MIN_WIREFRAME_PX) -> Box3D:
    """A fresh r in the sample's slot (same target action) applied to the GT box; the stored box
    when the new one is behind the camera or its wireframe degenerate (the perturb stage's rules)."""
    if t.slot[i] < 0:  # a fixed state (e.g. a detector's box, experiments.detbox): no slot to draw in
        return t.box(i)
    slot = SLOTS[int(t.slot[i])]
    gt = t.gt_box(i)
    r = sample_ratio(slot, rng)
    if gt.depth + r * gt.s_obj <= 0:
        return t.box(i)
    box = gt.shifted_depth(r * gt.s_obj)
    K = t.K[i].reshape(3, 3)
    if box.is_behind() or max(wireframe_extent(t.transform(i), box, K)) < min_px:
        return t.box(i)
    return box


def render_row(
    t: SampleTable, i: int, aug: DecisionAugmentConfig | None, rng: np.random.Generator | None, box: Box3D | None = None
) -> np.ndarray:
    """Sample i as the model sees it at 336 px: the crop with the (given, else stored) box's wireframe."""
    return render_view(t, i, aug, rng, box)[0]


def render_view(
    t: SampleTable, i: int, aug: DecisionAugmentConfig | None, rng: np.random.Generator | None, box: Box3D | None = None
) -> tuple[np.ndarray, CropTransform, bool]:
    """render_row's picture, the crop transform it was drawn with (crop jitter moves it) and whether
    the augmentation mirrored it: a camera-aware model's context follows both."""
    transform = t.transform(i)
    crop = load_crop(t.crop_file(i), transform.size)
    box = t.box(i) if box is None else box
    if aug is not None and rng is not None:
        if aug.crop_jitter > 0:
            crop, transform = jitter_crop(crop, transform, rng, aug.crop_jitter)
        if rng.random() < aug.blur_prob:
            crop = degrade(crop, rng)
        if aug.color_jitter > 0:
            crop = color_jitter(crop, rng, aug.color_jitter)
        if aug.noise_sd > 0:  # draws only when on: the default's augmentation stream stays as it was
            crop = add_noise(crop, rng, aug.noise_sd)
        if aug.jpeg_prob > 0 and rng.random() < aug.jpeg_prob:
            crop = jpeg_roundtrip(crop, rng)
    img = render_sample(crop, transform, box, t.K[i].reshape(3, 3))
    if aug is not None and rng is not None and aug.hflip and rng.random() < 0.5:
        return np.ascontiguousarray(img[:, ::-1]), transform, True
    return img, transform, False


def row_context(
    t: SampleTable,
    i: int,
    box: Box3D | None = None,
    transform: CropTransform | None = None,
    mirrored: bool = False,
    scene: bool = False,
) -> np.ndarray:
    """(C,) the camera-aware context of sample i with the (given, else stored) box and crop (decision.context),
    followed (scene) by its scene features relative to that box (decision.scene; zeros without a scene)."""
    box, transform = t.box(i) if box is None else box, t.transform(i) if transform is None else transform
    ctx = context_vector(t.K[i].reshape(3, 3), transform, box)
    ctx = mirror_context(ctx) if mirrored else ctx
    return np.concatenate([ctx, relative_scene(t.scene_raw(i), box.depth)]) if scene else ctx


class RenderedSamples(torch.utils.data.Dataset):
    """(image (3, S, S) float32, context (C,) float32, direction index 0..2, magnitude index 0..2 or -1,
    shift ratio r) per sample; the context is empty (0,) unless `context` (a camera-aware model).

    With `augment`, item i of epoch e draws its augmentation from RNG (seed, e, i): call
    set_epoch(e) before each epoch (DataLoader workers are re-created per epoch, so they see it).
    """

    def __init__(
        self,
        table: SampleTable,
        input_size: int,
        augment: DecisionAugmentConfig | None = None,
        seed: int = 0,
        context: bool = False,
        scene: bool = False,
    ):
        self.table, self.size, self.augment, self.seed, self.epoch = table, input_size, augment, seed, 0
        self.context, self.scene = context, scene

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.table)

    def __getitem__(self, i: int):
        t, i = self.table, int(i)
        rng = np.random.default_rng([self.seed, self.epoch, i]) if self.augment is not None else None
        box, r = t.box(i), float(t.r[i])
        if rng is not None and self.augment.resample_r and t.slot[i] >= 0:  # slot -1: a fixed box (detector's)
            box = redraw_box(t, i, rng)
            gt = t.gt_box(i)
            r = (box.depth - gt.depth) / gt.s_obj
        img, transform, mirrored = render_view(t, i, self.augment, rng, box)
        x = torch.from_numpy(preprocess([img], self.size)[0])
        ctx = row_context(t, i, box, transform, mirrored, self.scene) if self.context else np.zeros(0, np.float32)
        return x, torch.from_numpy(ctx), int(t.direction[i]) + 1, int(t.magnitude[i]), np.float32(r)


__all__ = [
    "REQUIRED_COLUMNS",
    "RenderedSamples",
    "SampleTable",
    "add_noise",
    "color_jitter",
    "concat_tables",
    "degrade",
    "jitter_crop",
    "jpeg_roundtrip",
    "load_crop",
    "read_samples",
    "render_row",
    "render_view",
    "row_context",
    "split_by_annotation",
]
