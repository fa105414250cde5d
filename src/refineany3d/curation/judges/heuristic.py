"""HeuristicJudge: a deterministic, offline STAND-IN for the VLM judge (backend "heuristic-standin").

It exists so the embedded default pipeline and CI run without a GPU or a server. It is NOT a
vision-language model and it is recorded as a stand-in in every output row, run description
and metrics file. What it can and cannot do:

  * image quality from image statistics of the box region at source resolution (no resampling):
    blur (variance of the Laplacian), RMS contrast, exposure (mean luminance, clipped pixels);
  * edge truncation from geometry: the fraction of the (projected) box outside the image,
    whether the box touches the image border, and the metadata `truncation`;
  * occlusion from metadata only (`visibility`; else IoU(bbox2D_tight, bbox2D_proj)): it cannot
    see an occluder;
  * box tightness from IoU(bbox2D_tight, bbox2D_proj) when both exist, else from how much
    texture the box holds compared with its surround (a box over empty background is "loose");
  * recognizable = the box holds a distinguishable object: enough pixels in the original image,
    some contrast, and an interior that differs from its surround (colour-histogram distance or
    texture); the part outside the image is edge truncation's business, not recognizability;
  * it CANNOT recognise categories: predicted_category is the claimed category when it is in the
    closed set and the cues are fine (agreement "agree" by construction), else "other" with
    agreement "uncertain". It therefore never rejects for a category conflict, which is the
    VLM's main job; use the openai or transformers backend for that.

All thresholds are in `HeuristicThresholds` and written to the run description.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from .base import CLOSED_SET, JudgeOutcome, JudgeRequest, Judgment, is_set_box

STANDIN_MODEL = "heuristic-v1"


@dataclass(frozen=True)
class HeuristicThresholds:
    """Cue thresholds (8-bit grey levels, pixels, fractions). Calibrated on the real KITTI frames
    in ../shared/data/real: their boxes measure Laplacian variance 480-4400 at source resolution;
    a Gaussian blur of sigma 2 px brings them to 10-35 (fair), sigma 4 px to 2-5 (poor)."""

    blur_poor: float = 8.0
    """Laplacian variance of the box at source resolution (JudgeRequest.patch) below this -> quality poor."""
    blur_fair: float = 40.0
    """... below this -> fair."""
    contrast_poor: float = 0.02
    """RMS contrast (grey std / 255) of the interior below this -> poor (a flat patch)."""
    contrast_fair: float = 0.05
    clipped_poor: float = 0.6
    """Fraction of interior pixels <= 5 or >= 250 above this -> poor (under/over-exposed)."""
    clipped_fair: float = 0.25
    dark_poor: float = 20.0
    """Mean grey level of the box below this -> poor (too dark to judge)."""
    bright_poor: float = 235.0
    """Mean grey level above this -> poor (washed out)."""
    min_side_px: float = 12.0
    """Shorter side of the box in the original image below this -> not recognizable."""
    surround_min: float = 0.08
    """Interior/surround colour-histogram distance (Bhattacharyya) below this, together with
    interior texture below texture_ratio_loose x the surround's -> the box holds no distinct object."""
    texture_ratio_loose: float = 0.35
    outside_partial: float = 0.02
    """Fraction of the box outside the image above this -> truncation partial."""
    outside_heavy: float = 0.3
    """... above this -> heavy (also: metadata truncation above this)."""
    visibility_partial: float = 0.75
    """Metadata visibility below this -> occlusion partial."""
    visibility_heavy: float = 0.4
    iou_loose: float = 0.75
    """IoU(bbox2D_tight, bbox2D_proj) below this -> tightness loose (and occlusion partial when
    visibility is unknown)."""
    iou_wrong: float = 0.5


@dataclass(frozen=True)
class Cues:
    """Measured cues of one request (all finite numbers; -1 = unknown metadata)."""

    lap_var: float
    contrast: float
    mean_lum: float
    clipped: float
    surround_dist: float
    texture_ratio: float
    min_side_px: float
    outside: float
    touches_edge: bool
    visibility: float
    truncation: float
    iou_tight_proj: float

    def summary(self) -> str:
        return ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in asdict(self).items())


class HeuristicJudge:
    """Deterministic image + metadata cues -> a Judgment. A named stand-in, not a VLM."""

    backend = "heuristic-standin"
    model = STANDIN_MODEL

    def __init__(self, thresholds: HeuristicThresholds | None = None) -> None:
        self.t = thresholds or HeuristicThresholds()

    def describe(self) -> dict:
        return {
            "backend": self.backend,
            "model": self.model,
            "stand_in": True,
            "note": "deterministic image/metadata cues; cannot recognise categories (agreement is "
            "'agree' by construction when cues are fine)",
            "thresholds": asdict(self.t),
        }

    def close(self) -> None:
        pass

    def judge(self, requests: Sequence[JudgeRequest]) -> list[JudgeOutcome]:
        return [self.judge_one(r) for r in requests]

    def judge_one(self, req: JudgeRequest) -> JudgeOutcome:
        cues = measure_cues(req)
        return JudgeOutcome(req.ann_id, "ok", self.decide(cues, req.claimed_category), raw=cues.summary())

    def decide(self, c: Cues, claimed: str) -> Judgment:
        quality = self.image_quality(c)
        recognizable = self.recognizable(c)
        fine = recognizable and quality != "poor" and claimed in CLOSED_SET
        return Judgment(
            recognizable=recognizable,
            predicted_category=claimed if fine else "other",
            category_agreement="agree" if fine else "uncertain",
            occlusion=self.occlusion(c),
            edge_truncation=self.edge_truncation(c),
            box_tightness=self.box_tightness(c),
            image_quality=quality,
            rationale=f"heuristic stand-in cues: {c.summary()}",
        )

    def image_quality(self, c: Cues) -> str:
        t = self.t
        if (
            c.lap_var < t.blur_poor
            or c.contrast < t.contrast_poor
            or c.clipped > t.clipped_poor
            or not t.dark_poor <= c.mean_lum <= t.bright_poor
        ):
            return "poor"
        if c.lap_var < t.blur_fair or c.contrast < t.contrast_fair or c.clipped > t.clipped_fair:
            return "fair"
        return "good"

    def recognizable(self, c: Cues) -> bool:
        t = self.t
        blends_in = c.surround_dist < t.surround_min and c.texture_ratio < t.texture_ratio_loose
        return c.min_side_px >= t.min_side_px and c.contrast >= t.contrast_poor and not blends_in

    def occlusion(self, c: Cues) -> str:
        t = self.t
        if c.visibility >= 0:
            return (
                "none"
                if c.visibility >= t.visibility_partial
                else ("partial" if c.visibility >= t.visibility_heavy else "heavy")
            )
        if math.isfinite(c.iou_tight_proj):
            return (
                "none"
                if c.iou_tight_proj >= t.iou_loose
                else ("partial" if c.iou_tight_proj >= t.iou_wrong else "heavy")
            )
        return "none"

    def edge_truncation(self, c: Cues) -> str:
        t = self.t
        frac = max(c.outside, c.truncation)
        if frac > t.outside_heavy:
            return "heavy"
        if frac > t.outside_partial or c.touches_edge:
            return "partial"
        return "none"

    def box_tightness(self, c: Cues) -> str:
        t = self.t
        if math.isfinite(c.iou_tight_proj):
            return (
                "tight"
                if c.iou_tight_proj >= t.iou_loose
                else ("loose" if c.iou_tight_proj >= t.iou_wrong else "wrong")
            )
        return "loose" if c.texture_ratio < t.texture_ratio_loose else "tight"


def measure_cues(req: JudgeRequest) -> Cues:
    """Image statistics of the box at source resolution (blur, contrast, exposure) and of the clean
    crop inside / around the box (surround contrast, texture), plus geometry and metadata."""
    gray = cv2.cvtColor(req.clean, cv2.COLOR_RGB2GRAY)  # (S, S)
    inner, ring = region_masks(req)  # (S, S) bool each
    grad = cv2.magnitude(cv2.Sobel(gray, cv2.CV_32F, 1, 0), cv2.Sobel(gray, cv2.CV_32F, 0, 1))  # (S, S)
    lap_var, g_in = patch_stats(req.patch if req.patch is not None else req.clean, gray[inner])
    meta = req.meta
    x1, y1, x2, y2 = req.box_xyxy
    proj = meta.get("bbox2D_proj")
    return Cues(
        lap_var=lap_var,
        contrast=_stat(np.std, g_in) / 255.0,
        mean_lum=_stat(np.mean, g_in),
        clipped=float(np.mean((g_in <= 5) | (g_in >= 250))) if g_in.size else 1.0,
        surround_dist=colour_distance(req.clean, inner, ring),
        texture_ratio=_texture_ratio(grad, inner, ring),
        min_side_px=float(min(x2 - x1, y2 - y1)),
        outside=outside_fraction(proj if is_set_box(proj) else req.box_xyxy, req.image_wh),
        touches_edge=touches_edge(req.box_xyxy, req.image_wh),
        visibility=_meta(meta, "visibility"),
        truncation=_meta(meta, "truncation"),
        iou_tight_proj=_meta(meta, "iou_tight_proj", math.nan),
    )


def patch_stats(patch_rgb: np.ndarray, fallback_grey: np.ndarray) -> tuple[float, np.ndarray]:
    """(Laplacian variance, grey values (N,) float64) of the source-resolution patch; the Laplacian
    skips a 1 px border (no padding artefacts). Falls back to the crop interior when the patch is tiny."""
    grey = cv2.cvtColor(patch_rgb, cv2.COLOR_RGB2GRAY)  # (h, w)
    if min(grey.shape) < 5:
        return 0.0, fallback_grey.astype(np.float64)
    lap = cv2.Laplacian(grey, cv2.CV_64F)[1:-1, 1:-1]  # (h-2, w-2)
    return float(lap.var()), grey.reshape(-1).astype(np.float64)


def region_masks(req: JudgeRequest, shrink: int = 3, gap: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Box interior (shrunk by `shrink` px) and the surround ring (crop minus the box grown by
    `gap` px), both restricted to crop pixels that come from inside the image (no padding)."""
    s = req.clean.shape[0]
    tf = req.transform
    (bx1, by1), (bx2, by2) = tf.to_crop(np.reshape(np.asarray(req.box_xyxy, dtype=np.float64), (2, 2)))
    (ix1, iy1), (ix2, iy2) = tf.to_crop(np.array([[0.0, 0.0], req.image_wh], dtype=np.float64))
    valid, inner, grown = (np.zeros((s, s), bool) for _ in range(3))
    valid[_span(iy1, iy2, s), _span(ix1, ix2, s)] = True
    inner[_span(by1 + shrink, by2 - shrink, s), _span(bx1 + shrink, bx2 - shrink, s)] = True
    grown[_span(by1 - gap, by2 + gap, s), _span(bx1 - gap, bx2 + gap, s)] = True
    return inner & valid, valid & ~grown


def _span(lo: float, hi: float, size: int) -> slice:
    """Pixels whose centre (k + 0.5) lies in [lo, hi), clipped to [0, size)."""
    a = min(max(int(np.ceil(lo - 0.5)), 0), size)
    return slice(a, min(max(int(np.ceil(hi - 0.5)), a), size))


def colour_distance(rgb: np.ndarray, inner: np.ndarray, ring: np.ndarray, bits: int = 3) -> float:
    """Bhattacharyya distance sqrt(1 - sum sqrt(p q)) of the RGB histograms (2^bits levels per
    channel) of interior and surround, in [0, 1]; 1.0 when either region is empty (treat as distinct)."""
    if not inner.any() or not ring.any():
        return 1.0
    q = (rgb >> (8 - bits)).astype(np.int32)  # (S, S, 3)
    idx = (q[..., 0] << (2 * bits)) | (q[..., 1] << bits) | q[..., 2]  # (S, S)
    n = 1 << (3 * bits)
    p_in = np.bincount(idx[inner], minlength=n) / inner.sum()
    p_ring = np.bincount(idx[ring], minlength=n) / ring.sum()
    return float(np.sqrt(max(1.0 - np.sum(np.sqrt(p_in * p_ring)), 0.0)))


def outside_fraction(box_xyxy, image_wh) -> float:
    """1 - area(box inside the image) / area(box)."""
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    w, h = image_wh
    area = max(x2 - x1, 0.0) * max(y2 - y1, 0.0)
    if area <= 0:
        return 1.0
    inside = max(min(x2, w) - max(x1, 0.0), 0.0) * max(min(y2, h) - max(y1, 0.0), 0.0)
    return float(1.0 - inside / area)


def touches_edge(box_xyxy, image_wh, tol: float = 1.0) -> bool:
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    w, h = image_wh
    return x1 <= tol or y1 <= tol or x2 >= w - tol or y2 >= h - tol


def _texture_ratio(grad: np.ndarray, inner: np.ndarray, ring: np.ndarray) -> float:
    """Mean gradient magnitude inside / in the surround (1.0 when the surround is empty or flat)."""
    if not inner.any():
        return 0.0
    g_ring = float(grad[ring].mean()) if ring.any() else 0.0
    return float(grad[inner].mean() / g_ring) if g_ring > 1e-6 else 1.0


def _stat(fn, values: np.ndarray) -> float:
    return float(fn(values)) if values.size else 0.0


def _meta(meta: dict, key: str, unknown: float = -1.0) -> float:
    """A metadata number, or `unknown` when it is missing / None / NaN."""
    v = meta.get(key)
    return float(v) if v is not None and math.isfinite(float(v)) else unknown
