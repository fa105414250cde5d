"""The `retrain` stage (paper §5.4, Table "auto-label"): train the same detector recipe on (a) the
auto-labels and (b) the refined auto-labels, and predict the test files with each. The GT-trained
detector is the `detect` stage's (same recipe, same params); the refined auto-labels are the
`refine` stage's (refineany3d.refine.files: data/refined/autolabels/<Name>_train.json).

    from refineany3d.detector.retrain import retrain
    summary = retrain(det_cfg, "data/autolabels", "data/refined/autolabels", test_files, "data/omni3d", out_root)

For every seed of `seeds` (params autolabel.retrain_seeds; a gain counts only where every seed
shows it): train on `<autolabels>/<Name>_train.json` -> `<models>/seed<s>/detector_autolabel/`, and
on the refined ones -> `<models>/seed<s>/detector_refined/` (detector.* params with that seed; the
last epoch is kept, the GT val split is only scored); then predict the test files ->
`<out>/seed<s>/detections_autolabel/`, `<out>/seed<s>/detections_refined/`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from ..config import DetectorConfig
from ..errors import DataError
from ..io.atomic import atomic_write_json


def retrain(
    cfg: DetectorConfig,
    autolabel_dir: str | Path,
    refined_dir: str | Path,
    test_files: list[Path],
    image_root: str | Path,
    out_root: str | Path,
    progress: bool = True,
    model_root: str | Path | None = None,
    seeds: Sequence[int] = (0,),
) -> dict:
    """The seeds above; writes <out_root>/retrain.json and returns it. Models go to model_root
    (default out_root)/seed<s>/detector_{autolabel,refined}."""
    from .train import expand_globs

    autolabel_dir, refined_dir = Path(autolabel_dir), Path(refined_dir)
    image_root, out_root = Path(image_root), Path(out_root)
    model_root = Path(model_root) if model_root is not None else out_root
    gt_train = expand_globs(cfg.train)
    for folder in (autolabel_dir, refined_dir):
        missing = [f.name for f in gt_train if not (folder / f.name).is_file()]
        if missing:
            raise DataError(folder, None, f"no label file for {', '.join(missing)} (stages autolabel / refine)")
    summary = {"autolabels": str(autolabel_dir), "refined": str(refined_dir), "seeds": [int(s) for s in seeds]}
    for seed in seeds:
        summary[f"seed{seed}"] = train_pair(
            replace(cfg, seed=int(seed)),
            gt_train,
            {"autolabel": autolabel_dir, "refined": refined_dir},
            test_files,
            image_root,
            model_root / f"seed{seed}",
            out_root / f"seed{seed}",
            progress,
        )
    atomic_write_json(out_root / "retrain.json", summary, indent=1)
    return summary


def train_pair(
    cfg: DetectorConfig,
    gt_train: list[Path],
    label_dirs: dict[str, Path],
    test_files: list[Path],
    image_root: Path,
    model_dir: Path,
    pred_dir: Path,
    progress: bool,
) -> dict:
    """One seed: a detector trained on each label folder (autolabel, refined), each predicting the test files."""
    from .predict import predict_files
    from .train import expand_globs, train_detector

    val = expand_globs(cfg.val) if cfg.val else []
    out = {}
    for labels, folder in label_dirs.items():
        files = [folder / f.name for f in gt_train]
        run = train_detector(cfg, files, val, image_root, model_dir / f"detector_{labels}", progress, labels=labels)
        pred = predict_files(
            model_dir / f"detector_{labels}", cfg, test_files, image_root, pred_dir / f"detections_{labels}", progress
        )
        out[labels] = {
            "train": run["train"],
            "final_val": run["final_val"],
            "seconds": run["seconds"],
            "predictions": pred["predictions"],
            "seed": cfg.seed,
        }
    return out


__all__ = ["retrain", "train_pair"]
