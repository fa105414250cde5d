"""KITTI object AP (2D bbox, BEV, 3D; R40 and R11; AOS), as the official devkit computes it.

    refineany3d eval kitti --gt training/label_2 --pred results/data [--split val.txt] --out ap.json

`evaluate_kitti(frames, gt, dt, params)` follows `cpp/evaluate_object.cpp` of the KITTI devkit and
its Python ports (kitti-object-eval-python, mmdet3d kitti_utils/eval.py) as docs/omni3d_kitti_spec.md
§4.5 describes them; docs/evaluation.md lists the rules. In short:

* Difficulty (GT): Easy / Moderate / Hard = min 2D height 40 / 25 / 25 px (ignored if <=), max
  occlusion 0 / 1 / 2, max truncation 0.15 / 0.30 / 0.50 (ignored if >). Detections lower than
  the min height (<) are ignored whatever their class.
* Classes: GT of the evaluated class are valid (0) or, filtered by difficulty, ignored (1); the
  neighbour class (Van for Car, Person_sitting for Pedestrian) is ignored (1); other classes are
  skipped (-1). Detections of other classes play no part. Names compare case-insensitively.
* DontCare regions: an unassigned valid detection whose overlap with a DontCare box, as a
  fraction of the detection's own area / volume (the metric's overlap, criterion 0), exceeds
  the min overlap is not a false positive.
* Matching: strict overlap > min overlap (Car 0.7, Pedestrian 0.5, Cyclist 0.5; `loose`: BEV /
  3D 0.5 / 0.25 / 0.25); a first pass collects TP scores (highest-score candidate), 41 recall
  thresholds are sampled from them, a second pass counts TP / FP / FN at each threshold
  (largest-overlap valid candidate). AP|R40 = mean of the max-filtered precision at points 1..40,
  AP|R11 = mean at points 0, 4, ..., 40, both x 100.
* A class is reported only if the submission has at least one detection of it; AOS only if no
  detection has alpha = -10.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit, prange

from ..errors import DataError
from ..geometry.iou import kitti_3d_iou_paired, kitti_bev_iou_paired
from ..io.atomic import atomic_write_json
from ..io.kitti import KittiObject, read_label_file

DIFFICULTIES = ("easy", "moderate", "hard")
MIN_HEIGHT = (40.0, 25.0, 25.0)
MAX_OCCLUSION = (0, 1, 2)
MAX_TRUNCATION = (0.15, 0.30, 0.50)
METRICS = ("bbox", "bev", "3d")
N_SAMPLE_PTS = 41
NEIGHBOUR_CLASS = {"car": "van", "pedestrian": "person_sitting"}
# Min overlap per class for (bbox, bev, 3d): the official leaderboard set and the Python ports'
# second, loose set (mmdet3d kitti_eval overlap_0_5).
MIN_OVERLAPS = {
    "strict": {
        "Car": (0.7, 0.7, 0.7),
        "Pedestrian": (0.5, 0.5, 0.5),
        "Cyclist": (0.5, 0.5, 0.5),
        "Van": (0.7, 0.7, 0.7),
        "Person_sitting": (0.5, 0.5, 0.5),
    },
    "loose": {
        "Car": (0.7, 0.5, 0.5),
        "Pedestrian": (0.5, 0.25, 0.25),
        "Cyclist": (0.5, 0.25, 0.25),
        "Van": (0.7, 0.5, 0.5),
        "Person_sitting": (0.5, 0.25, 0.25),
    },
}
DEFAULT_CLASSES = ("Car", "Pedestrian", "Cyclist")
NO_DETECTION = -10000000.0


@dataclass(frozen=True)
class KittiEvalParams:
    """Which classes and which overlap set to evaluate."""

    classes: tuple[str, ...] = DEFAULT_CLASSES
    """Evaluated classes, among Car, Pedestrian, Cyclist, Van, Person_sitting."""
    overlap_set: str = "strict"
    """'strict' (official: Car 0.7, Pedestrian / Cyclist 0.5) or 'loose' (BEV / 3D 0.5 / 0.25)."""

    def __post_init__(self) -> None:
        if self.overlap_set not in MIN_OVERLAPS:
            raise ValueError(f"overlap_set must be one of {sorted(MIN_OVERLAPS)}, got {self.overlap_set!r}")
        unknown = [c for c in self.classes if c not in MIN_OVERLAPS[self.overlap_set]]
        if unknown:
            raise ValueError(f"unknown KITTI classes {unknown}; known: {sorted(MIN_OVERLAPS['strict'])}")


# --------------------------------------------------------------------------------------------
# Flat per-frame arrays
# --------------------------------------------------------------------------------------------


@dataclass
class KittiRows:
    """All objects of all frames, frame after frame (file order inside a frame)."""

    start: np.ndarray  # (F + 1,) frame offsets
    name: list[str]  # lower-case type
    bbox: np.ndarray  # (N, 4) x1 y1 x2 y2
    truncated: np.ndarray  # (N,)
    occluded: np.ndarray  # (N,) int
    alpha: np.ndarray  # (N,)
    box7: np.ndarray  # (N, 7) x y z h w l ry (bottom centre)
    score: np.ndarray  # (N,) 0 for GT

    @staticmethod
    def from_frames(frames: list[list[KittiObject]]) -> KittiRows:
        objs = [o for f in frames for o in f]
        start = np.concatenate([[0], np.cumsum([len(f) for f in frames])]).astype(np.int64)
        return KittiRows(
            start=start,
            name=[o.type.lower() for o in objs],
            bbox=np.array([o.bbox for o in objs], dtype=np.float64).reshape(-1, 4),
            truncated=np.array([o.truncated for o in objs], dtype=np.float64),
            occluded=np.array([o.occluded for o in objs], dtype=np.int64),
            alpha=np.array([o.alpha for o in objs], dtype=np.float64),
            box7=np.array([(*o.location, *o.hwl, o.ry) for o in objs], dtype=np.float64).reshape(-1, 7),
            score=np.array([o.score or 0.0 for o in objs], dtype=np.float64),
        )


@dataclass
class PairOverlaps:
    """Per frame, the (D_f, G_f) detection x GT overlap block, row-major in one flat array."""

    start: np.ndarray  # (F + 1,) offsets into the flat arrays
    iou: dict[str, np.ndarray] = field(default_factory=dict)  # metric -> (P,) IoU
    det_frac: dict[str, np.ndarray] = field(default_factory=dict)  # metric -> (P,) inter / detection area


def _frame_pairs(gt: KittiRows, dt: KittiRows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start (F + 1,), detection index (P,), GT index (P,)) of all in-frame pairs."""
    gn, dn = np.diff(gt.start), np.diff(dt.start)
    pairs = gn * dn
    start = np.concatenate([[0], np.cumsum(pairs)]).astype(np.int64)
    frame = np.repeat(np.arange(pairs.size), pairs)  # (P,)
    local = np.arange(int(start[-1])) - start[frame]
    return start, dt.start[frame] + local // gn[frame], gt.start[frame] + local % gn[frame]


def _bbox_overlaps(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """2D IoU and intersection / area(a) (P,) of XYXY pairs, no +1, 0 for an empty intersection."""
    iw = np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0])
    ih = np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1])
    inter = np.where((iw > 0) & (ih > 0), iw * ih, 0.0)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    union = area_a + (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]) - inter
    iou = np.divide(inter, union, out=np.zeros_like(inter), where=inter > 0)
    frac = np.divide(inter, area_a, out=np.zeros_like(inter), where=inter > 0)
    return iou, frac


def _size(box7: np.ndarray, three_d: bool) -> np.ndarray:
    """BEV area l w (or volume h w l) of KITTI rows (P, 7); 0 for unset sizes."""
    h, w, l = box7[:, 3], box7[:, 4], box7[:, 5]
    ok = (h > 0) & (w > 0) & (l > 0)
    return np.where(ok, l * w * (h if three_d else 1.0), 0.0)


def _fraction_of_detection(iou: np.ndarray, size_d: np.ndarray, size_g: np.ndarray) -> np.ndarray:
    """Intersection / detection size from the IoU: I = IoU (a + b) / (1 + IoU)."""
    inter = iou * (size_d + size_g) / (1.0 + iou)
    return np.divide(inter, size_d, out=np.zeros_like(inter), where=size_d > 0)


def compute_overlaps(gt: KittiRows, dt: KittiRows) -> PairOverlaps:
    """2D, BEV and 3D overlaps of every in-frame detection x GT pair (exact, float64)."""
    start, pd, pg = _frame_pairs(gt, dt)
    out = PairOverlaps(start)
    out.iou["bbox"], out.det_frac["bbox"] = _bbox_overlaps(dt.bbox[pd], gt.bbox[pg])
    for metric, fn, three_d in (("bev", kitti_bev_iou_paired, False), ("3d", kitti_3d_iou_paired, True)):
        iou = fn(dt.box7[pd], gt.box7[pg]) if pd.size else np.zeros(0)  # (P,): all pairs in one call
        out.iou[metric] = iou
        out.det_frac[metric] = _fraction_of_detection(iou, _size(dt.box7[pd], three_d), _size(gt.box7[pg], three_d))
    return out


# --------------------------------------------------------------------------------------------
# cleanData
# --------------------------------------------------------------------------------------------


def clean_data(
    gt: KittiRows, dt: KittiRows, cls: str, difficulty: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(GT state (G,) in {-1, 0, 1}, detection state (D,), DontCare flag (G,), number of valid GT)."""
    cls = cls.lower()
    neighbour = NEIGHBOUR_CLASS.get(cls)
    names = np.array(gt.name, dtype=object)
    is_cls = names == cls
    height = gt.bbox[:, 3] - gt.bbox[:, 1]
    hard = (
        (gt.occluded > MAX_OCCLUSION[difficulty])
        | (gt.truncated > MAX_TRUNCATION[difficulty])
        | (height <= MIN_HEIGHT[difficulty])
    )
    gt_state = np.full(names.size, -1, dtype=np.int64)
    gt_state[is_cls & ~hard] = 0
    gt_state[(is_cls & hard) | (names == neighbour)] = 1
    dc = names == "dontcare"
    det_names = np.array(dt.name, dtype=object)
    det_state = np.where(det_names == cls, 0, -1).astype(np.int64)
    det_state[np.abs(dt.bbox[:, 3] - dt.bbox[:, 1]) < MIN_HEIGHT[difficulty]] = 1
    return gt_state, det_state, dc, int(np.sum(gt_state == 0))


# --------------------------------------------------------------------------------------------
# computeStatistics (numba)
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _assign(ov, gn, dn, det_state, scores, valid_score, min_overlap, compute_fp, assigned, i):
    """Detection chosen for GT i (local index) and whether it is an ignored one; -1: none."""
    det_idx, valid, max_overlap, assigned_ignored = -1, NO_DETECTION, 0.0, False
    for j in range(dn):
        if det_state[j] == -1 or assigned[j] or not valid_score[j]:
            continue
        o = ov[j * gn + i]
        if not compute_fp:
            if o > min_overlap and scores[j] > valid:
                det_idx, valid = j, scores[j]
        elif o > min_overlap and (o > max_overlap or assigned_ignored) and det_state[j] == 0:
            max_overlap, det_idx, valid, assigned_ignored = o, j, 1.0, False
        elif o > min_overlap and valid == NO_DETECTION and det_state[j] == 1:
            det_idx, valid, assigned_ignored = j, 1.0, True
    return det_idx


@njit(cache=True)
def _frame_statistics(
    ov, frac, gn, dn, gt_state, det_state, dc, scores, d_alpha, g_alpha, min_overlap, thresh, compute_fp, tp_scores
):
    """computeStatistics for one frame: (tp, fp, fn, similarity, n_tp_scores); TP scores are
    written to tp_scores. similarity is -1 when the frame has no TP and no FP."""
    assigned = np.zeros(dn, dtype=np.bool_)
    valid_score = np.ones(dn, dtype=np.bool_)
    if compute_fp:
        for j in range(dn):
            valid_score[j] = scores[j] >= thresh
    tp, fp, fn, n_scores, sim = 0, 0, 0, 0, 0.0
    for i in range(gn):
        if gt_state[i] == -1:
            continue
        j = _assign(ov, gn, dn, det_state, scores, valid_score, min_overlap, compute_fp, assigned, i)
        if j == -1:
            if gt_state[i] == 0:
                fn += 1
        elif gt_state[i] == 1 or det_state[j] == 1:
            assigned[j] = True
        else:
            tp += 1
            tp_scores[n_scores] = scores[j]
            n_scores += 1
            sim += (1.0 + np.cos(g_alpha[i] - d_alpha[j])) / 2.0
            assigned[j] = True
    if compute_fp:
        for j in range(dn):
            if not assigned[j] and det_state[j] == 0 and valid_score[j]:
                fp += 1
        for i in range(gn):  # DontCare regions, in GT order
            if not dc[i]:
                continue
            for j in range(dn):
                if assigned[j] or det_state[j] != 0 or not valid_score[j]:
                    continue
                if frac[j * gn + i] > min_overlap:
                    assigned[j] = True
                    fp -= 1
    if tp == 0 and fp == 0:
        sim = -1.0
    return tp, fp, fn, sim, n_scores


@njit(cache=True)
def first_pass(ov, frac, p_start, g_start, d_start, gt_state, det_state, dc, scores, d_alpha, g_alpha, min_overlap):
    """TP scores of all frames (compute_fp = false, threshold 0)."""
    out = np.empty(gt_state.size)
    n = 0
    for f in range(g_start.size - 1):
        g0, g1, d0, d1, p0 = g_start[f], g_start[f + 1], d_start[f], d_start[f + 1], p_start[f]
        _, _, _, _, k = _frame_statistics(
            ov[p0:],
            frac[p0:],
            g1 - g0,
            d1 - d0,
            gt_state[g0:g1],
            det_state[d0:d1],
            dc[g0:g1],
            scores[d0:d1],
            d_alpha[d0:d1],
            g_alpha[g0:g1],
            min_overlap,
            0.0,
            False,
            out[n:],
        )
        n += k
    return out[:n]


@njit(cache=True, parallel=True)
def second_pass(
    ov, frac, p_start, g_start, d_start, gt_state, det_state, dc, scores, d_alpha, g_alpha, min_overlap, thresholds
):
    """Summed (tp, fp, fn, similarity) (n_thresholds, 4) over all frames at each threshold
    (thresholds in parallel; frames in order within each, so sums are deterministic)."""
    pr = np.zeros((thresholds.size, 4))
    for t in prange(thresholds.size):
        scratch = np.empty(gt_state.size + 1)
        for f in range(g_start.size - 1):
            g0, g1, d0, d1, p0 = g_start[f], g_start[f + 1], d_start[f], d_start[f + 1], p_start[f]
            tp, fp, fn, sim, _ = _frame_statistics(
                ov[p0:],
                frac[p0:],
                g1 - g0,
                d1 - d0,
                gt_state[g0:g1],
                det_state[d0:d1],
                dc[g0:g1],
                scores[d0:d1],
                d_alpha[d0:d1],
                g_alpha[g0:g1],
                min_overlap,
                thresholds[t],
                True,
                scratch,
            )
            pr[t, 0] += tp
            pr[t, 1] += fp
            pr[t, 2] += fn
            if sim != -1.0:
                pr[t, 3] += sim
    return pr


def get_thresholds(scores: np.ndarray, n_gt: int) -> np.ndarray:
    """The devkit's recall sampling: at most 41 score thresholds from the sorted TP scores."""
    scores = np.sort(scores)[::-1]
    current, out = 0.0, []
    for i, score in enumerate(scores.tolist()):
        l_recall = (i + 1) / n_gt
        r_recall = (i + 2) / n_gt if i < len(scores) - 1 else l_recall
        if (r_recall - current) < (current - l_recall) and i < len(scores) - 1:
            continue
        out.append(score)
        current += 1.0 / (N_SAMPLE_PTS - 1.0)
    return np.array(out, dtype=np.float64)


def max_filtered(values: np.ndarray) -> np.ndarray:
    """values[j] = max(values[j:]) (the devkit's interpolation)."""
    return np.maximum.accumulate(values[::-1])[::-1]


def ap_r40(precision: np.ndarray) -> float:
    return float(np.sum(precision[1:N_SAMPLE_PTS]) / 40 * 100)


def ap_r11(precision: np.ndarray) -> float:
    return float(np.sum(precision[0:N_SAMPLE_PTS:4]) / 11 * 100)


# --------------------------------------------------------------------------------------------
# eval_class
# --------------------------------------------------------------------------------------------


def eval_class_metric(
    gt: KittiRows,
    dt: KittiRows,
    ov: PairOverlaps,
    metric: str,
    cls: str,
    difficulty: int,
    min_overlap: float,
    compute_aos: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """(precision (41,), aos (41,)) of one class, difficulty and metric, max-filtered."""
    gt_state, det_state, dc, n_gt = clean_data(gt, dt, cls, difficulty)
    args = (
        ov.iou[metric],
        ov.det_frac[metric],
        ov.start,
        gt.start,
        dt.start,
        gt_state,
        det_state,
        dc,
        dt.score,
        dt.alpha,
        gt.alpha,
        float(min_overlap),
    )
    precision, aos = np.zeros(N_SAMPLE_PTS), np.zeros(N_SAMPLE_PTS)
    if n_gt == 0:
        return precision, aos  # no valid GT: no TP score, no threshold, AP 0
    thresholds = get_thresholds(first_pass(*args), n_gt)
    if thresholds.size == 0:
        return precision, aos
    pr = second_pass(*args, thresholds)  # (n_thr, 4)
    denom = pr[:, 0] + pr[:, 1]
    n = thresholds.size
    precision[:n] = np.divide(pr[:, 0], denom, out=np.zeros(n), where=denom > 0)
    if compute_aos:
        aos[:n] = np.divide(pr[:, 3], denom, out=np.zeros(n), where=denom > 0)
    return max_filtered(precision), max_filtered(aos)


def evaluate_kitti(
    gt_frames: list[list[KittiObject]], dt_frames: list[list[KittiObject]], params: KittiEvalParams | None = None
) -> dict:
    """{class: {"bbox_R40" | "bev_R40" | "3d_R40" | "bbox_R11" | ... | "aos_R40" | "aos_R11":
    {"easy", "moderate", "hard"}}} for the classes that have at least one detection."""
    params = params or KittiEvalParams()
    if len(gt_frames) != len(dt_frames):
        raise ValueError(f"{len(gt_frames)} GT frames but {len(dt_frames)} detection frames")
    gt, dt = KittiRows.from_frames(gt_frames), KittiRows.from_frames(dt_frames)
    ov = compute_overlaps(gt, dt)
    compute_aos = bool(dt.alpha.size) and not np.any(dt.alpha == -10)
    det_names = set(dt.name)
    result = {}
    for cls in params.classes:
        if cls.lower() not in det_names:
            continue  # the devkit evaluates a class only if the submission has a detection of it
        result[cls] = _class_result(gt, dt, ov, cls, MIN_OVERLAPS[params.overlap_set][cls], compute_aos)
    return result


def _class_result(gt, dt, ov, cls, overlaps, compute_aos) -> dict:
    out: dict[str, dict[str, float]] = {}
    for metric, min_overlap in zip(METRICS, overlaps):
        aos_here = compute_aos and metric == "bbox"
        for key in (f"{metric}_R40", f"{metric}_R11") + (("aos_R40", "aos_R11") if aos_here else ()):
            out[key] = {}
        for d, level in enumerate(DIFFICULTIES):
            prec, aos = eval_class_metric(gt, dt, ov, metric, cls, d, min_overlap, aos_here)
            out[f"{metric}_R40"][level], out[f"{metric}_R11"][level] = ap_r40(prec), ap_r11(prec)
            if aos_here:
                out["aos_R40"][level], out["aos_R11"][level] = ap_r40(aos), ap_r11(aos)
    return out


# --------------------------------------------------------------------------------------------
# Folders
# --------------------------------------------------------------------------------------------


@dataclass
class KittiFolders:
    """What was read: the evaluated frame ids and what was left out."""

    frames: list[str]
    pred_missing: list[str]  # evaluated frames without a result file (read as no detections)
    pred_not_evaluated: list[str]  # result files of frames that are not evaluated


def read_split(path: str | Path) -> list[str]:
    """Frame ids of an ImageSets file, one per line (blank lines allowed)."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise DataError(path, None, "split file not found") from None
    ids = [ln.strip() for ln in lines if ln.strip()]
    for i, s in enumerate(ids):
        if not s.isdigit():
            raise DataError(path, f"line {i + 1}", f"frame id must be digits, got {s!r}")
    return ids


def _check_results(path: Path, objs: list[KittiObject]) -> list[KittiObject]:
    for i, o in enumerate(objs):
        if o.score is None:
            raise DataError(path, f"object {i + 1} ({o.type})", "a result row needs 16 columns (the last is the score)")
    return objs


def read_kitti_folders(
    gt_dir: str | Path, pred_dir: str | Path, split: str | Path | None = None, missing_pred: str = "error"
) -> tuple[list[list[KittiObject]], list[list[KittiObject]], KittiFolders]:
    """GT label_2 and result files of the evaluated frames (the split list, else every GT file).

    missing_pred: 'error' (the devkit refuses a submission without a result file for every
    frame) or 'empty' (read a missing file as no detections; the frames are listed)."""
    gt_dir, pred_dir = Path(gt_dir), Path(pred_dir)
    for d, what in ((gt_dir, "GT label folder"), (pred_dir, "result folder")):
        if not d.is_dir():
            raise DataError(d, None, f"{what} not found")
    if missing_pred not in ("error", "empty"):
        raise ValueError(f"missing_pred must be 'error' or 'empty', got {missing_pred!r}")
    frames = read_split(split) if split else sorted(p.stem for p in gt_dir.glob("*.txt"))
    if not frames:
        raise DataError(gt_dir, None, "no frames to evaluate (no label files)")
    gts, dts, missing = [], [], []
    for fid in frames:
        gpath = gt_dir / f"{fid}.txt"
        if not gpath.is_file():
            raise DataError(gpath, f"frame {fid}", "GT label file not found")
        gts.append(read_label_file(gpath))
        ppath = pred_dir / f"{fid}.txt"
        if ppath.is_file():
            dts.append(_check_results(ppath, read_label_file(ppath)))
        elif missing_pred == "empty":
            dts.append([])
            missing.append(fid)
        else:
            raise DataError(
                ppath, f"frame {fid}", "result file not found (use missing_pred='empty' to read it as none)"
            )
    evaluated = set(frames)
    extra = sorted(p.stem for p in pred_dir.glob("*.txt") if p.stem not in evaluated)
    return gts, dts, KittiFolders(frames, missing, extra)


def evaluate_kitti_folders(
    gt_dir: str | Path,
    pred_dir: str | Path,
    out_path: str | Path | None = None,
    split: str | Path | None = None,
    params: KittiEvalParams | None = None,
    missing_pred: str = "error",
) -> tuple[dict, KittiFolders]:
    """Read, evaluate and (optionally) write the result JSON atomically."""
    gts, dts, folders = read_kitti_folders(gt_dir, pred_dir, split, missing_pred)
    result = evaluate_kitti(gts, dts, params)
    if out_path is not None:
        atomic_write_json(out_path, result, indent=1)
    return result, folders
