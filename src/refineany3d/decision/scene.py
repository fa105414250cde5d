"""The scene inputs of a decision query (issue 12, item 4 first half): the ground plane's opinion.

A crop cannot tell a box a few percent too large from one a few percent too close; the ground
plane that every object of the image stands on can (refine.scene). A scene-aware decision CNN
reads, beside the picture and the camera context (decision.context), the scene fusion's opinions
on the object's depth (refine.fusion, under the val-fitted calibration `models/fusion.json`), all
RELATIVE to the depth of the box being judged, so that the second call of the loop (a moved box)
reads how far it now is from each opinion:

    scene_available       1 when the object had a calibration, a score and a 2D box, else 0
                          (Refine3D's perturbed-GT crops, the paper's slot samples): all others 0 then
    fused_log_diff        log(d_fused / d): the inverse-variance fusion of detector and ground (shrink 1)
    detector_log_diff     log(d_detector / d): 0 on the first call, minus the move made on the second
    row_available, row_log_diff, row_sd          the 2D-bottom-row ground depth (bias-corrected) and its sd
    center_available, center_log_diff, center_sd the bottom-face ground depth and its sd
    laplace_b             -log(score), the detector's own uncertainty
    log1p_chi2, inv_boxes the plane fit's consistency and 1 / (1 + boxes it was fitted on)

Per object it is computed ONCE, from the detector's boxes of its image (leave-one-out, never a GT
field), as a raw vector of absolute log depths (`raw_scene`; for one image's boxes:
refine.backends.cnn.object_scenes); `relative_scene` turns it into the features above for any
current depth. A left-right mirror changes none of them. Torch-free, and it imports nothing of
refine/ (the calibration is passed in).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..geometry.box import Box3D

SCENE_FEATURES = (
    "scene_available",
    "fused_log_diff",
    "detector_log_diff",
    "row_available",
    "row_log_diff",
    "row_sd",
    "center_available",
    "center_log_diff",
    "center_sd",
    "laplace_b",
    "log1p_chi2",
    "inv_boxes",
)
LOG_SLOTS = ((1, 0), (2, 0), (4, 3), (7, 6))  # (raw index of a log depth, index of its availability flag)
MAX_SD = 1.0  # log-depth sds are clipped here (a near-useless opinion)


@dataclass(frozen=True)
class SceneInput:
    """One object's raw scene vector (absolute log depths; layout SCENE_FEATURES), set by a
    scene-aware backend's prepare_image on RefineObject.scene."""

    raw: np.ndarray  # (F,)


def reads_scene(names) -> bool:
    """Whether a model's recorded context features include the scene's."""
    return SCENE_FEATURES[0] in list(names or ())


def unavailable() -> np.ndarray:
    """(F,) the raw vector of an object without scene information."""
    return np.zeros(len(SCENE_FEATURES), np.float64)


def raw_scene(cal, box: Box3D, score: float, hint, category: str = "") -> np.ndarray:
    """(F,) one object's raw scene vector from its leave-one-out ground hint under a DatasetFusion."""
    d0 = float(box.depth)
    row = hint is not None and hint.row is not None and cal.use_row
    ctr = hint is not None and hint.center is not None and cal.use_center
    rb = cal.row_bias_by_category.get(category, cal.row_bias)
    cb = cal.center_bias_by_category.get(category, cal.center_bias)
    fused = np.log(d0) + replace(cal, shrink=1.0).fused_log_move(d0, score, hint, category)
    return np.array(
        [
            1.0,
            fused,
            np.log(d0),
            float(row),
            np.log(hint.row) - rb if row else 0.0,
            min(hint.row_sd, MAX_SD) if row else 0.0,
            float(ctr),
            np.log(hint.center) - cb if ctr else 0.0,
            min(hint.center_sd, MAX_SD) if ctr else 0.0,
            -np.log(min(max(score, 1e-9), 1 - 1e-9)),
            np.log1p(hint.chi2_dof) if hint is not None else 0.0,
            1.0 / (1 + (hint.n_boxes if hint is not None else 0)),
        ]
    )


def relative_scene(raw: np.ndarray | None, depth: float) -> np.ndarray:
    """(F,) float32 features of a box at `depth` (order SCENE_FEATURES): each available log depth
    minus log(depth); all zeros without a scene."""
    if raw is None or not raw[0]:
        return np.zeros(len(SCENE_FEATURES), np.float32)
    out = np.array(raw, dtype=np.float64, copy=True)
    for i, flag in LOG_SLOTS:
        out[i] = out[i] - np.log(depth) if out[flag] else 0.0
    return out.astype(np.float32)


def scene_matrix(raws: Sequence[np.ndarray | None], depths: Sequence[float]) -> np.ndarray:
    """(B, F) float32 relative scene features of a batch."""
    rows = [relative_scene(r, d) for r, d in zip(raws, depths)]
    return np.stack(rows) if rows else np.zeros((0, len(SCENE_FEATURES)), np.float32)


__all__ = [
    "SCENE_FEATURES",
    "SceneInput",
    "raw_scene",
    "reads_scene",
    "relative_scene",
    "scene_matrix",
    "unavailable",
]
