"""Wireframe pictures of 3D boxes: GT solid, predictions dashed, one colour per category.

Edges are clipped at the near plane before projection (geometry.project), so a box that is
partly behind the camera still draws correctly. The heading face (local +x, the front of a car
under KITTI's ry) is marked with a cross. Run: `refineany3d viz --dataset F.json --image-root D
[--pred P.json] --out DIR`.
"""

from __future__ import annotations

import colorsys
import hashlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from .geometry.box import HEADING_FACE, Box3D
from .geometry.camera import Camera
from .geometry.project import NEAR_PLANE, clip_edges_near, clip_segments_near
from .imagefile import read_rgb
from .io.atomic import atomic_write_bytes
from .io.omni3d import Omni3DDataset, annotation_box, prediction_box


@dataclass(frozen=True)
class Style:
    """How one box is drawn."""

    color: tuple[int, int, int]  # BGR
    dashed: bool = False
    thickness: int = 2


def category_color(name: str) -> tuple[int, int, int]:
    """A stable, saturated BGR colour per category name (hash -> hue)."""
    hue = int(hashlib.md5(name.encode()).hexdigest()[:6], 16) / 0xFFFFFF
    r, g, b = colorsys.hsv_to_rgb(hue, 0.85, 1.0)
    return int(b * 255), int(g * 255), int(r * 255)


def draw_segment(img: np.ndarray, p: np.ndarray, q: np.ndarray, style: Style) -> None:
    """One edge, solid or dashed (dash 8 px, gap 6 px); cv2 clips to the image itself."""
    if not style.dashed:
        cv2.line(img, _pt(p), _pt(q), style.color, style.thickness, cv2.LINE_AA)
        return
    length = float(np.linalg.norm(q - p))
    n = max(int(length // 14), 1)
    for k in range(n):
        a, b = p + (q - p) * (k * 14 / max(length, 1e-9)), p + (q - p) * min((k * 14 + 8) / max(length, 1e-9), 1.0)
        cv2.line(img, _pt(a), _pt(b), style.color, style.thickness, cv2.LINE_AA)


def _pt(p: np.ndarray) -> tuple[int, int]:
    return int(round(float(np.clip(p[0], -1e5, 1e5)))), int(round(float(np.clip(p[1], -1e5, 1e5))))


def draw_box(img: np.ndarray, box: Box3D, camera: Camera, style: Style, label: str | None = None) -> bool:
    """Draw the wireframe, the heading-face cross and a label; False if nothing is in front."""
    corners = box.corners()  # (8, 3)
    seg3d, _ = clip_edges_near(corners, NEAR_PLANE)  # (K, 2, 3)
    if len(seg3d) == 0:
        return False
    for p, q in camera.project(seg3d):  # (2, 2) each
        draw_segment(img, p, q, style)
    face = corners[HEADING_FACE]  # (4, 3)
    diag, _ = clip_segments_near(face[[0, 1]], face[[2, 3]], NEAR_PLANE)  # the face's two diagonals
    for p, q in camera.project(diag) if len(diag) else ():
        draw_segment(img, p, q, Style(style.color, style.dashed, 1))
    if label:
        draw_label(img, camera.project(seg3d.reshape(-1, 3)), label, style.color)
    return True


def draw_label(img: np.ndarray, pts: np.ndarray, text: str, color: tuple[int, int, int]) -> None:
    """Text on a filled tag above the box's topmost projected point, kept inside the image."""
    x = int(np.clip(pts[:, 0].min(), 0, img.shape[1] - 1))
    y = int(np.clip(pts[:, 1].min() - 4, 12, img.shape[0] - 1))
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
    cv2.rectangle(img, (x, y - th - 3), (x + tw + 2, y + 2), color, -1)
    cv2.putText(img, text, (x + 1, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)


def render_image(img: np.ndarray, camera: Camera, gt: list[dict], preds: list[dict], min_score: float) -> np.ndarray:
    """A copy of img with the GT annotations (solid) and predictions (dashed) drawn."""
    out = img.copy()
    for ann in gt:
        box = annotation_box(ann)
        if box is not None:
            draw_box(out, box, camera, Style(category_color(ann["category_name"])), ann["category_name"])
    for pred in preds:
        if pred["score"] < min_score:
            continue
        name = pred.get("category_name", str(pred["category_id"]))
        draw_box(
            out,
            prediction_box(pred),
            camera,
            Style(category_color(name), dashed=True, thickness=1),
            f"{name} {pred['score']:.2f}",
        )
    draw_legend(out, bool(preds))
    return out


def draw_legend(img: np.ndarray, with_preds: bool) -> None:
    """Bottom-left key: solid = ground truth, dashed = prediction, cross = heading face."""
    text = "solid: GT   dashed: prediction   X: heading face" if with_preds else "solid: GT   X: heading face"
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
    y = img.shape[0] - 6
    cv2.rectangle(img, (2, y - th - 4), (tw + 8, y + 3), (255, 255, 255), -1)
    cv2.putText(img, text, (5, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)


def visualize_dataset(
    ds: Omni3DDataset,
    image_root: str | Path,
    out_dir: str | Path,
    preds: list[dict] | None = None,
    min_score: float = 0.0,
    max_images: int | None = None,
) -> list[Path]:
    """Write one PNG per image (GT + predictions) to out_dir; returns the written paths."""
    by_image = ds.annotations_by_image()
    pred_by_image: dict[int, list[dict]] = {}
    for p in preds or []:
        pred_by_image.setdefault(int(p["image_id"]), []).append(p)
    images = ds.images[:max_images] if max_images else ds.images
    written = []
    for image in tqdm(images, desc="viz", unit="img"):
        path = Path(image_root) / image["file_path"]
        img = cv2.cvtColor(read_rgb(path, image, ds.path), cv2.COLOR_RGB2BGR)
        pic = render_image(
            img,
            ds.camera(image),
            by_image.get(int(image["id"]), []),
            pred_by_image.get(int(image["id"]), []),
            min_score,
        )
        ok, buf = cv2.imencode(".png", pic)
        written.append(
            atomic_write_bytes(Path(out_dir) / f"{Path(image['file_path']).stem}_{image['id']}.png", buf.tobytes())
        )
    return written
