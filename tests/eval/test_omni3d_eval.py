"""Omni3D AP3D evaluator: spec vectors T5-T8, hand-built cases, a loop-by-loop COCOeval reference
on random data, the CLI, and the real KITTI frames with Point-GNN predictions."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from refineany3d.cli import main
from refineany3d.errors import DataError
from refineany3d.eval import Omni3DEvalParams, Omni3DFilter, evaluate_omni3d, is_ignore
from refineany3d.eval.omni3d import reference_valid
from refineany3d.eval.omni3d_rules import DATASET_CATEGORIES, DEFAULT_GROUPS, dataset_categories
from refineany3d.geometry import Box3D, box3d_iou, rotation_y
from refineany3d.io import Omni3DDataset, save_omni3d, save_results

K = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]
NAMES = {1: "car", 0: "pedestrian", 3: "cyclist"}
ONE_THR = Omni3DEvalParams(iou_thresholds=(0.5,), summary_thresholds=(0.5,))


def ann(i, img, center, dims=(1.0, 1.0, 1.0), cid=1, ry=0.0, box2d=(100, 100, 200, 200), **kw):
    b = Box3D(center, dims, rotation_y(ry))
    a = {
        "id": i,
        "image_id": img,
        "category_id": cid,
        "category_name": NAMES[cid],
        "valid3D": True,
        "behind_camera": False,
        **b.to_json(),
        "bbox2D_tight": list(box2d),
        "bbox2D_proj": list(box2d),
        "bbox2D_trunc": list(box2d),
        "truncation": 0.0,
        "visibility": 1.0,
        "lidar_pts": -1,
        "segmentation_pts": -1,
        "depth_error": -1,
    }
    a.update(kw)
    return a


def pred(img, center, score, dims=(1.0, 1.0, 1.0), cid=1, ry=0.0, box2d=(100, 100, 200, 200)):
    b = Box3D(center, dims, rotation_y(ry))
    x1, y1, x2, y2 = box2d
    return {
        "image_id": img,
        "category_id": cid,
        "score": score,
        "bbox": [x1, y1, x2 - x1, y2 - y1],
        "bbox3D": b.corners().tolist(),
        "center_cam": b.center.tolist(),
        "dimensions": b.dims.tolist(),
        "pose": b.R.tolist(),
    }


def dataset(annotations, n_images=1, name="Toy", split="test", cats=(1,), first_image=1):
    images = [
        {"id": first_image + i, "dataset_id": 0, "width": 640, "height": 480, "K": K, "file_path": f"{i}.png"}
        for i in range(n_images)
    ]
    return Omni3DDataset(
        info={"id": 0, "name": name, "split": split},
        images=images,
        categories=[{"id": c, "name": NAMES[c]} for c in cats],
        annotations=annotations,
    )


# ------------------------------------------------------------------ spec vectors


@pytest.mark.parametrize(
    "shift, expected",
    [
        (0.5, {"AP3D": 60.0, "AP3D@15": 100.0, "AP3D@25": 100.0, "AP3D@50": 0.0}),
        (0.25, {"AP3D": 100.0}),
        (0.96 / 1.04, {"AP3D": 0.0}),
    ],
)
def test_t5_one_gt_one_detection(shift, expected):
    """T5: unit cubes shifted by d have IoU (1-d)/(1+d): 1/3 -> 60, 0.6 -> 100, 0.04 -> 0."""
    r = evaluate_omni3d([dataset([ann(1, 1, [0, 0, 10])])], [pred(1, [shift, 0, 10], 0.9)])
    for key, value in expected.items():
        assert r["overall"][key] == pytest.approx(value, abs=1e-9)
    assert r["per_category"]["car"] == pytest.approx(expected["AP3D"], abs=1e-9)


FAR = [50.0, 0.0, 10.0]  # a detection that overlaps nothing


@pytest.mark.parametrize(
    "n_gt, dets, expected",
    [
        (1, [("tp", 0.9), ("dup", 0.8)], 1.0),
        (1, [("fp", 0.9), ("tp", 0.8)], 0.5),
        (2, [("tp", 0.9)], 51 / 101),
        (2, [("tp", 0.9), ("fp", 0.8), ("tp2", 0.7)], (51 + 50 * 2 / 3) / 101),
    ],
)
def test_t6_coco_101_point_interpolation(n_gt, dets, expected):
    gts = [ann(1, 1, [0, 0, 10]), ann(2, 1, [3, 0, 10])][:n_gt]
    where = {"tp": [0, 0, 10], "dup": [0, 0, 10], "tp2": [3, 0, 10], "fp": FAR}
    preds = [pred(1, where[kind], s) for kind, s in dets]
    r = evaluate_omni3d([dataset(gts)], preds, ONE_THR)
    assert r["overall"]["AP3D"] == pytest.approx(100 * expected, abs=1e-9)


@pytest.mark.parametrize("depth, in_range", [(10.0, "NM"), (35.0, "MF"), (1e5, "F"), (5.0, "N")])
def test_t7_depth_range_edges_are_inclusive(depth, in_range):
    r = evaluate_omni3d([dataset([ann(1, 1, [0, 0, depth])])], [pred(1, [0, 0, depth], 0.9)])
    for label in "NMF":
        value = r["overall"][f"AP3D-{label}"]
        assert (value == pytest.approx(100.0)) if label in in_range else value is None, (label, value)


def test_t8_ignore_rule_edges_at_test_thresholds():
    filt = Omni3DFilter()
    H = 480.0
    base = ann(1, 1, [0, 0, 10], box2d=(0, 100, 50, 130.01))
    assert not is_ignore(base, H, filt)
    for box in [(0, 100, 50, 130.0), (0, 0, 50, 720.0)]:  # exactly 0.0625 H and exactly 1.5 H
        assert is_ignore(ann(1, 1, [0, 0, 10], box2d=box), H, filt)
    assert not is_ignore(ann(1, 1, [0, 0, 10], box2d=(0, 0, 50, 719.9)), H, filt)
    cases = [
        ({"truncation": 0.33333333}, True),
        ({"truncation": 0.3333}, False),
        ({"truncation": -1}, False),
        ({"visibility": 0.33333333}, True),
        ({"visibility": 0.3334}, False),
        ({"visibility": -1}, False),
        ({"lidar_pts": -1}, False),
        ({"lidar_pts": 0}, True),
        ({"lidar_pts": 3}, False),
        ({"segmentation_pts": 0}, True),
        ({"depth_error": 0.5}, False),
        ({"depth_error": 0.51}, True),
        ({"behind_camera": True}, True),
        ({"valid3D": False}, True),
        ({"dimensions": [0.0, 1, 1]}, True),
        ({"category_name": "dontcare"}, True),
    ]
    for override, expected in cases:
        assert is_ignore({**base, **override}, H, filt) is expected, override


def test_height_rule_reads_trunc_then_proj_box():
    filt = Omni3DFilter()
    a = ann(1, 1, [0, 0, 10], box2d=(0, 100, 50, 200))
    assert not is_ignore({**a, "bbox2D_trunc": [-1] * 4, "bbox2D_proj": [0, 100, 50, 200]}, 480, filt)
    assert is_ignore({**a, "bbox2D_trunc": [-1] * 4, "bbox2D_proj": [0, 100, 50, 110]}, 480, filt)
    assert is_ignore({**a, "bbox2D_trunc": [0, 100, 50, 110]}, 480, filt)  # tight is not used (not modal)


# ------------------------------------------------------------------ hand-built cases


def test_detection_on_ignored_gt_is_neither_tp_nor_fp():
    gts = [ann(1, 1, [0, 0, 10]), ann(2, 1, [3, 0, 10], truncation=0.5)]  # the second is ignored
    preds = [pred(1, [3, 0, 10], 0.95), pred(1, [0, 0, 10], 0.5)]  # best score on the ignored GT
    r = evaluate_omni3d([dataset(gts)], preds, ONE_THR)
    assert r["overall"]["AP3D"] == pytest.approx(100.0)
    assert r["counts"]["datasets"]["Toy_test"]["gt"]["ignored"] == 1


def test_match_prefers_regular_gt_and_stops_at_ignored_ones():
    """The detection overlaps a regular GT (IoU 1/3) and an ignored GT (IoU 1): once it holds the
    regular GT it does not move to the ignored one, so it is a TP at t <= 1/3, else ignored."""
    gts = [ann(1, 1, [0.5, 0, 10]), ann(2, 1, [0, 0, 10], truncation=0.9)]
    r = evaluate_omni3d([dataset(gts)], [pred(1, [0, 0, 10], 0.9)])
    assert r["overall"]["AP3D@15"] == pytest.approx(100.0)
    assert r["overall"]["AP3D@50"] == pytest.approx(0.0)  # regular GT missed, the detection ignored
    assert r["overall"]["AP3D"] == pytest.approx(60.0)


def test_empty_images_and_images_with_only_detections():
    gts = [ann(1, 1, [0, 0, 10])]
    preds = [pred(1, [0, 0, 10], 0.5), pred(2, [0, 0, 10], 0.9)]  # image 2 has no GT: a FP ranked first
    r = evaluate_omni3d([dataset(gts, n_images=3)], preds, ONE_THR)
    assert r["overall"]["AP3D"] == pytest.approx(50.0)
    r = evaluate_omni3d([dataset([], n_images=2)], [])
    assert r["overall"]["AP3D"] is None and r["per_category"]["car"] is None


def test_max_dets_keeps_the_100_best_per_image_and_category():
    gts = [ann(1, 1, [0, 0, 10])]
    preds = [pred(1, FAR, 0.9) for _ in range(100)] + [pred(1, [0, 0, 10], 0.1)]
    r = evaluate_omni3d([dataset(gts)], preds, ONE_THR)
    assert r["overall"]["AP3D"] == pytest.approx(0.0)
    assert r["counts"]["datasets"]["Toy_test"]["predictions"]["beyond_max_dets"] == 1
    r = evaluate_omni3d(
        [dataset(gts)], preds, Omni3DEvalParams(iou_thresholds=(0.5,), summary_thresholds=(0.5,), max_dets=101)
    )
    assert r["overall"]["AP3D"] > 0


def test_proximity_rule_for_non_exhaustive_datasets():
    gts = [ann(1, 1, [0, 0, 10], box2d=(100, 100, 200, 200))]
    preds = [
        pred(1, FAR, 0.9, box2d=(400, 300, 450, 350)),  # no 2D overlap with any GT: ignored
        pred(1, [0, 0, 10], 0.5, box2d=(100, 100, 200, 200)),
        pred(2, FAR, 0.95, box2d=(100, 100, 200, 200)),
    ]  # image without GT: stays a FP
    kitti = evaluate_omni3d([dataset(gts, n_images=2)], preds[:2], ONE_THR)
    sun = evaluate_omni3d([dataset(gts, n_images=2, name="SUNRGBD")], preds[:2], ONE_THR)
    assert kitti["overall"]["AP3D"] == pytest.approx(50.0)
    assert sun["overall"]["AP3D"] == pytest.approx(100.0)
    assert sun["counts"]["datasets"]["SUNRGBD_test"]["predictions"]["proximity_rule"]
    sun = evaluate_omni3d([dataset(gts, n_images=2, name="SUNRGBD")], preds, ONE_THR)
    assert sun["overall"]["AP3D"] == pytest.approx(50.0)


def test_predictions_of_classes_outside_the_dataset_are_dropped_and_counted():
    gts = [ann(1, 1, [0, 0, 10])]
    preds = [pred(1, FAR, 0.99, cid=0), pred(1, [0, 0, 10], 0.5)]  # pedestrian is not a Toy class
    r = evaluate_omni3d([dataset(gts)], preds, ONE_THR)
    assert r["overall"]["AP3D"] == pytest.approx(100.0)
    assert r["counts"]["datasets"]["Toy_test"]["predictions"]["dropped_category_not_in_dataset"] == 1


def test_prediction_on_an_unknown_image_or_with_a_wrong_name_is_an_error():
    with pytest.raises(DataError, match=r"prediction\[0\] \(image_id 9\)"):
        evaluate_omni3d([dataset([ann(1, 1, [0, 0, 10])])], [pred(9, [0, 0, 10], 0.5)])
    bad = {**pred(1, [0, 0, 10], 0.5), "category_name": "chair"}
    with pytest.raises(DataError, match="category_name is 'chair'"):
        evaluate_omni3d([dataset([ann(1, 1, [0, 0, 10])])], [bad])


def test_zero_annotation_id_quirk():
    gts = [ann(0, 1, [0, 0, 10])]
    assert evaluate_omni3d([dataset(gts)], [pred(1, [0, 0, 10], 0.9)], ONE_THR)["overall"]["AP3D"] == 0.0
    off = Omni3DEvalParams(iou_thresholds=(0.5,), summary_thresholds=(0.5,), zero_id_quirk=False)
    assert evaluate_omni3d([dataset(gts)], [pred(1, [0, 0, 10], 0.9)], off)["overall"]["AP3D"] == pytest.approx(100)


def test_non_planar_detection_gets_iou_zero_and_is_counted():
    p = pred(1, [0, 0, 10], 0.9)
    p["bbox3D"][6] = [p["bbox3D"][6][0], p["bbox3D"][6][1] + 0.01, p["bbox3D"][6][2]]  # bend one corner 1 cm
    assert not reference_valid(np.array([p["bbox3D"]]))[0]
    r = evaluate_omni3d([dataset([ann(1, 1, [0, 0, 10])])], [p], ONE_THR)
    assert r["overall"]["AP3D"] == 0.0
    assert r["counts"]["datasets"]["Toy_test"]["predictions"]["boxes_invalid_iou0"] == 1


def test_pooling_merges_pr_curves_across_datasets():
    """Per dataset each class is perfect, but pooled the FP of dataset B (score 0.9) outranks the
    TP of dataset A (score 0.5): the pooled curve is worse than either per-dataset one."""
    a = dataset([ann(1, 1, [0, 0, 10])], name="A")
    b = dataset([ann(2, 2, [0, 0, 10])], name="B", first_image=2)
    preds = [pred(1, [0, 0, 10], 0.5), pred(2, [0, 0, 10], 0.95), pred(2, FAR, 0.9)]
    r = evaluate_omni3d([a, b], preds, ONE_THR)
    assert r["per_dataset"]["A_test"]["AP3D"] == pytest.approx(100.0)
    assert r["per_dataset"]["B_test"]["AP3D"] == pytest.approx(100.0)
    assert r["overall"]["AP3D"] == pytest.approx(100 * (51 + 50 * 2 / 3) / 101)


def test_category_sets_and_default_groups_match_omni3d():
    groups = {g: set().union(*(dataset_categories(m, m) for m in members)) for g, members in DEFAULT_GROUPS.items()}
    assert groups["Omni3D"] == set(Omni3DFilter().category_names) and len(groups["Omni3D"]) == 50
    assert len(groups["Omni3D_In"]) == 38 and groups["Omni3D_In"] == DATASET_CATEGORIES["SUNRGBD"]
    assert len(groups["Omni3D_Out"]) == 11 and "bicycle" in groups["Omni3D_In"] & groups["Omni3D_Out"]
    assert dataset_categories("Hypersim_test", "Hypersim") == DATASET_CATEGORIES["Hypersim"] - {"toilet"}


def test_per_dataset_omni3d_ap_and_group_rows():
    names = {1: "car", 0: "pedestrian", 3: "cyclist"}
    gts = [ann(1, 1, [0, 0, 10], cid=1), ann(2, 1, [3, 0, 10], cid=0), ann(3, 1, [6, 0, 10], cid=3)]
    preds = [pred(1, [0, 0, 10], 0.9, cid=1), pred(1, [3, 0, 10], 0.8, cid=0)]
    kitti = dataset(gts, name="KITTI", cats=tuple(names))
    r = evaluate_omni3d([kitti], preds)
    row = r["per_dataset"]["KITTI_test"]
    assert row["per_category"] == pytest.approx({"pedestrian": 100.0, "car": 100.0, "cyclist": 0.0})
    assert row["AP3D"] == pytest.approx(200 / 3)
    assert row["Omni3D_AP3D"] is None  # van and truck, KITTI classes, were not evaluated
    assert r["groups"] == {"Omni3D": None, "Omni3D_In": None, "Omni3D_Out": None}
    groups = {"Street": ("SynthStreet",), "Everything": ("SynthStreet", "KITTI")}
    synth = dataset(gts, name="SynthStreet", cats=tuple(names))
    r = evaluate_omni3d([synth], preds, Omni3DEvalParams(groups=groups))
    assert r["per_dataset"]["SynthStreet_test"]["Omni3D_AP3D"] == pytest.approx(200 / 3)
    assert r["groups"]["Street"] == pytest.approx(200 / 3) and r["groups"]["Everything"] is None


# ------------------------------------------------------------------ loop-by-loop reference


def reference_ap(gts, dts, cat_ids, img_ids, thrs, ranges, rec_thrs, prox=False):
    """Omni3Deval.evaluateImg + accumulate written as the reference's plain loops (precision
    (T, R, K, A)); gts / dts: dicts with image_id, category_id, id, ignore, depth, corners, box2d."""
    evals = {}
    for k in cat_ids:
        for a, (lo, hi) in enumerate(ranges):
            for img in img_ids:
                g = [x for x in gts if x["image_id"] == img and x["category_id"] == k]
                d = sorted(
                    [x for x in dts if x["image_id"] == img and x["category_id"] == k], key=lambda x: -x["score"]
                )[:100]
                if g or d:
                    evals.setdefault((k, a), []).append(reference_image(g, d, thrs, lo, hi, prox))
    precision = -np.ones((len(thrs), len(rec_thrs), len(cat_ids), len(ranges)))
    for (k, a), E in evals.items():
        scores = np.concatenate([e[0] for e in E])
        inds = np.argsort(-scores, kind="mergesort")
        dtm = np.concatenate([e[1] for e in E], axis=1)[:, inds]
        dtig = np.concatenate([e[2] for e in E], axis=1)[:, inds]
        npig = sum(e[3] for e in E)
        if npig == 0:
            continue
        for t in range(len(thrs)):
            tp = np.cumsum(dtm[t] & ~dtig[t]).astype(float)
            fp = np.cumsum(~dtm[t] & ~dtig[t]).astype(float)
            rc, pr = tp / npig, list(tp / (fp + tp + np.spacing(1)))
            for i in range(len(tp) - 1, 0, -1):
                pr[i - 1] = max(pr[i - 1], pr[i])
            q = np.zeros(len(rec_thrs))
            for ri, pi in enumerate(np.searchsorted(rc, rec_thrs, side="left")):
                if pi < len(pr):
                    q[ri] = pr[pi]
            precision[t, :, cat_ids.index(k), a] = q
    return precision


def reference_image(g, d, thrs, lo, hi, prox):
    gig = [1 if (x["ignore"] or x["depth"] < lo or x["depth"] > hi) else 0 for x in g]
    order = np.argsort(gig, kind="mergesort")
    g, gig = [g[i] for i in order], [gig[i] for i in order]
    ious = box3d_iou(
        np.array([x["corners"] for x in d]).reshape(-1, 8, 3), np.array([x["corners"] for x in g]).reshape(-1, 8, 3)
    )
    iou2d = np.array([[iou2d_xyxy(x["box2d"], y["box2d"]) for y in g] for x in d]).reshape(len(d), len(g))
    T = len(thrs)
    dtm, dtig, gtm = np.zeros((T, len(d)), bool), np.zeros((T, len(d)), bool), np.zeros((T, len(g)), bool)
    for t, thr in enumerate(thrs):
        for di in range(len(d)):
            best, m = min(thr, 1 - 1e-10), -1
            for gi in range(len(g)):
                if (prox and iou2d[di, gi] <= 0.3) or gtm[t, gi]:
                    continue
                if m > -1 and gig[m] == 0 and gig[gi] == 1:
                    break
                if ious[di, gi] < best:
                    continue
                best, m = ious[di, gi], gi
            if m > -1:
                dtig[t, di], dtm[t, di], gtm[t, m] = gig[m], True, True
    out = np.array([(x["depth"] < lo or x["depth"] > hi) for x in d], bool)
    dtig |= ~dtm & out[None]
    if prox and len(g) and len(d):
        dtig |= ~np.any(iou2d > 0.3, axis=1)[None]
    return np.array([x["score"] for x in d]), dtm, dtig, sum(1 for v in gig if v == 0)


def iou2d_xyxy(a, b):
    iw, ih = min(a[2], b[2]) - max(a[0], b[0]), min(a[3], b[3]) - max(a[1], b[1])
    inter = iw * ih if iw > 0 and ih > 0 else 0.0
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def random_case(seed, n_images=25):
    """GT with ignored and out-of-range objects, noisy detections, duplicates, FPs, tied scores."""
    rng = np.random.default_rng(seed)
    anns, preds, aid = [], [], 1
    for img in range(1, n_images + 1):
        for cid in NAMES:
            for _ in range(int(rng.integers(0, 4))):
                c = [
                    rng.uniform(-8, 8),
                    rng.uniform(-1, 1),
                    rng.choice([rng.uniform(3, 12), rng.uniform(8, 40), 10.0, 35.0]),
                ]
                dims, ry = rng.uniform(0.5, 3, 3), rng.uniform(-3, 3)
                u, v = rng.uniform(0, 500), rng.uniform(0, 400)
                box = (u, v, u + rng.uniform(20, 120), v + rng.uniform(20, 120))
                anns.append(ann(aid, img, c, dims, cid, ry, box, truncation=float(rng.choice([0.0, 0.0, 0.0, 0.5]))))
                aid += 1
                for _ in range(int(rng.choice([0, 1, 1, 1, 2]))):
                    cn = np.asarray(c) + rng.normal(0, 0.3, 3)
                    b2 = tuple(np.asarray(box) + rng.normal(0, 15, 4))
                    preds.append(
                        pred(
                            img,
                            cn,
                            round(float(rng.uniform()), 1),
                            dims * rng.uniform(0.8, 1.2, 3),
                            cid,
                            ry + rng.normal(0, 0.3),
                            b2,
                        )
                    )
            for _ in range(int(rng.integers(0, 2))):
                preds.append(
                    pred(
                        img,
                        [rng.uniform(-8, 8), 0, rng.uniform(3, 50)],
                        round(float(rng.uniform()), 1),
                        rng.uniform(0.5, 3, 3),
                        cid,
                        0.0,
                        (10, 10, 60, 80),
                    )
                )
    return anns, preds


@pytest.mark.parametrize("seed, name", [(0, "Rand"), (1, "Rand"), (2, "SUNRGBD")])
def test_matches_loop_reference_on_random_data(seed, name):
    anns, preds = random_case(seed)
    ds = dataset(anns, n_images=25, name=name, cats=tuple(NAMES))
    params = Omni3DEvalParams()
    r = evaluate_omni3d([ds], preds, params)
    filt = params.filter
    gts = [
        {
            "image_id": a["image_id"],
            "category_id": a["category_id"],
            "ignore": is_ignore(a, 480, filt),
            "depth": a["center_cam"][2],
            "corners": a["bbox3D_cam"],
            "box2d": a["bbox2D_trunc"],
        }
        for a in anns
    ]
    dts = [
        {
            "image_id": p["image_id"],
            "category_id": p["category_id"],
            "score": p["score"],
            "depth": float(np.mean(np.asarray(p["bbox3D"])[:, 2])),
            "corners": p["bbox3D"],
            "box2d": [p["bbox"][0], p["bbox"][1], p["bbox"][0] + p["bbox"][2], p["bbox"][1] + p["bbox"][3]],
        }
        for p in preds
    ]
    cat_ids = sorted(NAMES)
    prec = reference_ap(
        gts,
        dts,
        cat_ids,
        list(range(1, 26)),
        params.iou_thresholds,
        params.ranges_array.tolist(),
        np.asarray(params.recall_thresholds),
        prox=name == "SUNRGBD",
    )
    for k, cid in enumerate(cat_ids):
        expected = 100 * np.mean(prec[:, :, k, 0][prec[:, :, k, 0] > -1])
        assert r["per_category"][NAMES[cid]] == pytest.approx(expected, abs=1e-9)
    for a, label in enumerate(["AP3D", "AP3D-N", "AP3D-M", "AP3D-F"]):
        p = prec[:, :, :, a]
        assert r["overall"][label] == pytest.approx(100 * np.mean(p[p > -1]), abs=1e-9)
    p = prec[2]  # threshold 0.15
    assert r["overall"]["AP3D@15"] == pytest.approx(100 * np.mean(p[:, :, 0][p[:, :, 0] > -1]), abs=1e-9)
    assert 5 < r["overall"]["AP3D"] < 95  # a non-trivial case


# ------------------------------------------------------------------ CLI and real data


def test_cli_writes_the_result_json(tmp_path, capsys):
    save_omni3d(dataset([ann(1, 1, [0, 0, 10])], name="KITTI"), tmp_path / "KITTI_test.json")
    save_results([pred(1, [0.5, 0, 10], 0.9)], tmp_path / "pred.json")
    out = tmp_path / "ap.json"
    rc = main(
        [
            "eval",
            "omni3d",
            "--gt",
            str(tmp_path / "KITTI_test.json"),
            "--pred",
            str(tmp_path / "pred.json"),
            "--out",
            str(out),
            "--group",
            "Out=KITTI",
        ]
    )
    assert rc == 0 and "AP3D 60.00" in capsys.readouterr().out
    r = json.loads(out.read_text())
    assert set(r["overall"]) == {"AP3D", "AP3D@15", "AP3D@25", "AP3D@50", "AP3D-N", "AP3D-M", "AP3D-F"}
    assert r["per_dataset"]["KITTI_test"]["AP3D"] == pytest.approx(60.0) and r["groups"] == {"Out": None}
    assert (
        main(
            [
                "eval",
                "omni3d",
                "--gt",
                str(tmp_path / "missing.json"),
                "--pred",
                str(tmp_path / "pred.json"),
                "--out",
                str(out),
            ]
        )
        == 2
    )


def test_real_kitti_frames_with_gt_and_pointgnn_predictions(kitti_roots, pointgnn_dir):
    from refineany3d.io import kitti_results_dir_to_predictions, kitti_root_to_omni3d

    ds = kitti_root_to_omni3d(kitti_roots["pr653"], image_id_offset=1)  # annotation ids >= 1000: no id-0 quirk
    evaluated = set(Omni3DFilter().category_names)
    gt_preds = [
        {
            **pred(a["image_id"], a["center_cam"], 1.0),
            "dimensions": a["dimensions"],
            "pose": a["R_cam"],
            "bbox3D": a["bbox3D_cam"],
            "category_id": a["category_id"],
        }
        for a in ds.annotations
        if a["valid3D"] and a["category_name"] in evaluated
    ]
    r = evaluate_omni3d([ds], gt_preds)
    present = {n: v for n, v in r["per_category"].items() if v is not None}
    assert present and all(v == pytest.approx(100.0) for v in present.values()), r["per_category"]
    preds, _ = kitti_results_dir_to_predictions(pointgnn_dir, ds, True)
    r = evaluate_omni3d([ds], preds)
    car = r["per_category"]["car"]
    assert car is not None and 0.0 < car < 100.0
    assert math.isclose(r["overall"]["AP3D"], np.mean([v for v in r["per_category"].values() if v is not None]))
