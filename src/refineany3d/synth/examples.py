"""The example pictures of docs/synthetic.md: per sub-dataset, the GT wireframes on a rendered
scene, and one object with its GT box (solid) next to the same box moved along its camera ray
too far and too close by one of the paper's steps (large 1.10 s_obj; medium 0.55 s_obj on the
tabletop), dashed.

    python -m refineany3d.synth.examples [--out docs/examples] [--seed 0]

Writes <regime>_gt.png and <regime>_depth_error.png (palette PNGs, a few hundred KB at most).
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from ..io.atomic import atomic_write_bytes
from ..viz import Style, draw_box, draw_label, render_image
from .annotate import annotate
from .catalog import REGIMES
from .layout import sample_scene
from .render import render

STEP = {"street": 1.10, "room": 1.10, "tabletop": 0.55}  # x s_obj: <step_large> / <step_medium>
PREFERRED = {
    "street": ("car", "van"),
    "room": ("chair", "cabinet", "night stand", "sofa", "desk", "table"),
    "tabletop": ("laptop", "cereal box", "keyboard"),
}
GT, FAR, NEAR = (60, 220, 60), (40, 40, 235), (235, 150, 30)  # BGR


def focal_object(anns: list[dict], height: int, names: tuple[str, ...]) -> int | None:
    """Index of the largest clean object of the preferred categories, between 1/4 and 2/3 of the
    image tall, if any."""
    best, best_h = None, 0.25 * height
    for k, a in enumerate(anns):
        h = a["bbox2D_proj"][3] - a["bbox2D_proj"][1]
        clean = a["visibility"] >= 0.95 and a["truncation"] == 0
        if a["category_name"] in names and clean and best_h < h < 0.67 * height:
            best, best_h = k, h
    return best


def pick_scene(regime: str, seed: int, width: int = 640, height: int = 480):
    """The first scene (seed, seed + 1, ...) with a focal object: scene, frame, annotations, focal index."""
    for s in range(seed, seed + 200):
        scene = sample_scene(regime, np.random.default_rng(s), width, height, allow_novel=False)
        frame = render(scene)
        anns = annotate(scene, scene.camera, frame)
        k = focal_object(anns, height, PREFERRED[regime])
        if k is not None:
            return scene, frame, anns, k
    raise RuntimeError(f"no {regime} scene with a large clean object in seeds {seed}..{seed + 199}")


def depth_error_picture(scene, frame, k: int, step: float) -> np.ndarray:
    """The focal object's GT box (solid) and the same box too far / too close by step x s_obj (dashed)."""
    img = frame.image.copy()
    box = scene.objects[k].box
    dz = step * box.s_obj
    draw_box(img, box.with_depth(box.depth + dz), scene.camera, Style(FAR, dashed=True), "too far")
    draw_box(
        img, box.with_depth(max(box.depth - dz, 0.5 * box.depth)), scene.camera, Style(NEAR, dashed=True), "too close"
    )
    draw_box(img, box, scene.camera, Style(GT), f"GT {scene.objects[k].name}")
    text = f"solid: GT   dashed: moved along its ray by {step:.2f} s_obj = {dz:.2f} m (GT depth {box.depth:.2f} m)"
    draw_label(img, np.array([[4.0, 18.0]]), text, (255, 255, 255))
    return img


def palette_png(img_bgr: np.ndarray) -> bytes:
    """A 256-colour PNG (deterministic median-cut palette, no dithering): small enough for docs/."""
    pil = Image.fromarray(cv2.cvtColor(img_bgr, cv2.COLOR_BGR2RGB))
    q = pil.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    buf = io.BytesIO()
    q.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def make_examples(out_dir: str | Path, seed: int = 0) -> list[Path]:
    """Write the two pictures of every regime into out_dir; returns their paths."""
    out_dir = Path(out_dir)
    written = []
    for regime in REGIMES:
        scene, frame, anns, k = pick_scene(regime, seed)
        gt = render_image(frame.image, scene.camera, anns, [], 0.0)
        written.append(atomic_write_bytes(out_dir / f"{regime}_gt.png", palette_png(gt)))
        err = depth_error_picture(scene, frame, k, STEP[regime])
        written.append(atomic_write_bytes(out_dir / f"{regime}_depth_error.png", palette_png(err)))
    return written


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/examples"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for p in make_examples(args.out, args.seed):
        print(f"{p} ({p.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    main()
