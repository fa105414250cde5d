"""KITTI evaluator: spec vectors T9-T11, DontCare / height / duplicate cases, folders and CLI, and
parity with the mmdetection3d port of the official devkit on a seeded 80-frame case and on the
real Point-GNN results."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from refineany3d.cli import main
from refineany3d.errors import DataError
from refineany3d.eval.kitti import (
    KittiEvalParams,
    KittiRows,
    clean_data,
    evaluate_kitti,
    evaluate_kitti_folders,
    get_thresholds,
    read_kitti_folders,
)
from refineany3d.io import KittiObject, write_label_file

from .kitti_parity_case import write_parity_case

CAR_HWL = (1.5, 1.6, 3.9)
PED_HWL = (1.75, 0.6, 0.8)


def obj(
    kind, x=0.0, z=20.0, hwl=CAR_HWL, bbox=(100.0, 100.0, 200.0, 200.0), score=None, trunc=0.0, occ=0, ry=0.0, alpha=0.0
):
    return KittiObject(kind, trunc, occ, alpha, bbox, hwl, (x, 1.6, z), ry, score)


def perfect(gt: KittiObject, score: float, kind: str | None = None) -> KittiObject:
    return KittiObject(kind or gt.type, -1, -1, gt.alpha, gt.bbox, gt.hwl, gt.location, gt.ry, score)


def spaced(kind, n, hwl=CAR_HWL, start=0):
    """n objects of one class, 10 m apart, each with its own 2D box (height 100 px: Easy)."""
    return [
        obj(kind, x=10.0 * (i + start), hwl=hwl, bbox=(10.0 * (i + start), 100.0, 10.0 * (i + start) + 50, 200.0))
        for i in range(n)
    ]


def ap(result, cls, metric="3d_R40", level="moderate"):
    return result[cls][metric][level]


# ------------------------------------------------------------------ spec vectors


@pytest.mark.parametrize(
    "n_gt, r11, r40",
    [
        (1, 9.0909, 0.0),
        (2, 9.0909, 2.5),
        (10, 27.2727, 22.5),
        (40, 90.9091, 97.5),
        (41, 100.0, 100.0),
        (60, 100.0, 100.0),
    ],
)
def test_t9_sampler_with_few_gt(n_gt, r11, r40):
    gts = spaced("Car", n_gt)
    frames = [[g] for g in gts]
    dets = [[perfect(g, 1.0 - 0.001 * i)] for i, g in enumerate(gts)]
    r = evaluate_kitti(frames, dets)
    for metric in ("bbox", "bev", "3d"):
        assert r["Car"][f"{metric}_R11"]["easy"] == pytest.approx(r11, abs=1e-4)
        assert r["Car"][f"{metric}_R40"]["easy"] == pytest.approx(r40, abs=1e-9)
    assert r["Car"]["aos_R40"]["easy"] == pytest.approx(r40, abs=1e-9)  # perfect alpha: AOS = AP


def test_get_thresholds_keeps_at_most_41():
    assert get_thresholds(np.linspace(1, 0, 200), 200).size == 41
    assert get_thresholds(np.array([0.5]), 1).tolist() == [0.5]


def test_t10_difficulty_edges():
    gt = KittiRows.from_frames([[obj("Car", bbox=(0, 100, 50, 140.0)), obj("Car", bbox=(0, 100, 50, 125.0))]])
    dt = KittiRows.from_frames(
        [[obj("Car", bbox=(0, 100, 50, 125.0), score=1.0), obj("Car", bbox=(0, 100, 50, 124.99), score=1.0)]]
    )
    easy, moderate, hard = (clean_data(gt, dt, "Car", d) for d in range(3))
    assert easy[0].tolist() == [1, 1] and moderate[0].tolist() == [0, 1] and hard[0].tolist() == [0, 1]
    assert moderate[1].tolist() == [0, 1]  # a 25.0 px detection is kept (< 25 is ignored)
    assert easy[1].tolist() == [1, 1] and moderate[3] == 1
    occluded = KittiRows.from_frames([[obj("Car", occ=1), obj("Car", trunc=0.30), obj("Car", trunc=0.31)]])
    states = [clean_data(occluded, dt, "Car", d)[0].tolist() for d in range(3)]
    assert states == [[1, 1, 1], [0, 0, 1], [0, 0, 0]]


def test_t11_neighbour_classes_are_neither_tp_nor_fp():
    cars = spaced("Car", 41)
    dets = [perfect(c, 0.5 + 0.001 * i) for i, c in enumerate(cars)]
    van = obj("Van", x=-20.0, bbox=(500, 100, 560, 200), hwl=(2.2, 1.9, 5.0))
    truck = obj("Truck", x=-20.0, bbox=(500, 100, 560, 200), hwl=(3.2, 2.6, 10.0))
    base = evaluate_kitti([cars], [dets])
    with_van = evaluate_kitti([cars + [van]], [dets + [perfect(van, 0.99, "Car")]])
    with_truck = evaluate_kitti([cars + [truck]], [dets + [perfect(truck, 0.99, "Car")]])
    for metric in ("bbox_R40", "bev_R40", "3d_R40"):
        assert ap(base, "Car", metric) == pytest.approx(100.0)
        assert ap(with_van, "Car", metric) == pytest.approx(100.0)
        assert ap(with_truck, "Car", metric) == pytest.approx(100 * 41 / 42)  # a FP ranked first
    gt = KittiRows.from_frames([cars + [van]])
    assert clean_data(gt, KittiRows.from_frames([dets]), "Car", 0)[3] == 41  # the Van is not counted
    peds = spaced("Pedestrian", 41, PED_HWL)
    sitting = obj("Person_sitting", x=-20.0, bbox=(500, 100, 530, 180), hwl=(1.2, 0.6, 0.9))
    pdets = [perfect(p, 0.5 + 0.001 * i) for i, p in enumerate(peds)] + [perfect(sitting, 0.99, "Pedestrian")]
    r = evaluate_kitti([peds + [sitting]], [pdets])
    assert ap(r, "Pedestrian", "3d_R40") == pytest.approx(100.0)
    assert "Car" not in r and "Cyclist" not in r  # classes without a detection are not evaluated


def test_dontcare_region_removes_2d_false_positives_only():
    cars = spaced("Car", 41)
    dc = KittiObject("DontCare", -1, -1, -10, (600, 100, 700, 200), (-1, -1, -1), (-1000, -1000, -1000), -10)
    fp = obj("Car", x=-30.0, bbox=(610, 110, 690, 190), score=0.99)  # inside the region, matches no GT
    dets = [perfect(c, 0.5 + 0.001 * i) for i, c in enumerate(cars)] + [fp]
    r = evaluate_kitti([cars + [dc]], [dets])
    assert ap(r, "Car", "bbox_R40") == pytest.approx(100.0)
    assert ap(r, "Car", "3d_R40") == pytest.approx(100 * 41 / 42)  # the unset 3D box of DontCare overlaps nothing
    r = evaluate_kitti([cars], [dets])
    assert ap(r, "Car", "bbox_R40") == pytest.approx(100 * 41 / 42)


def test_low_detections_are_ignored_and_duplicates_are_false_positives():
    cars = spaced("Car", 41)
    dets = [perfect(c, 0.5 + 0.001 * i) for i, c in enumerate(cars)]
    low = obj("Car", x=-30.0, bbox=(600, 100, 640, 124.0), score=0.99)  # 24 px: ignored at every level
    mid = obj("Car", x=-30.0, bbox=(600, 100, 640, 130.0), score=0.99)  # 30 px: FP at Moderate, ignored at Easy
    r = evaluate_kitti([cars], [dets + [low]])
    assert ap(r, "Car", "3d_R40", "easy") == pytest.approx(100.0) and ap(r, "Car") == pytest.approx(100.0)
    r = evaluate_kitti([cars], [dets + [mid]])
    assert ap(r, "Car", "3d_R40", "easy") == pytest.approx(100.0)
    assert ap(r, "Car", "3d_R40", "moderate") == pytest.approx(100 * 41 / 42)
    # a duplicate scored below every TP threshold never counts (precision is sampled at TP scores);
    # one scored inside the TP range is a FP at the lower thresholds
    r = evaluate_kitti([cars], [dets + [perfect(cars[0], 0.1)]])
    assert ap(r, "Car", "bbox_R40") == pytest.approx(100.0)
    r = evaluate_kitti([cars], [[perfect(cars[0], 0.99)] + dets[1:] + [perfect(cars[0], 0.52)]])
    assert 100 * 41 / 42 < ap(r, "Car", "bbox_R40") < 100.0


def test_overlap_must_exceed_the_minimum_strictly():
    cars = spaced("Car", 41)
    # shift along x by d: BEV IoU (3.9 - d) / (3.9 + d); 0.7 exactly at d = 0.6882352941
    d = 3.9 * 0.3 / 1.7
    shifted = [
        KittiObject("Car", -1, -1, 0.0, c.bbox, c.hwl, (c.location[0] + d, 1.6, c.location[2]), 0.0, 0.5) for c in cars
    ]
    loose = evaluate_kitti([cars], [shifted], KittiEvalParams(overlap_set="loose"))
    strict = evaluate_kitti(
        [cars],
        [
            [
                KittiObject("Car", -1, -1, 0.0, c.bbox, c.hwl, (c.location[0] + d - 1e-6, 1.6, c.location[2]), 0.0, 0.5)
                for c in cars
            ]
        ],
    )
    assert ap(loose, "Car", "bev_R40") == pytest.approx(100.0)  # 0.7 > 0.5
    assert ap(strict, "Car", "bev_R40") == pytest.approx(100.0)  # just above 0.7
    at_limit = evaluate_kitti(
        [cars],
        [
            [
                KittiObject("Car", -1, -1, 0.0, c.bbox, c.hwl, (c.location[0] + d + 1e-6, 1.6, c.location[2]), 0.0, 0.5)
                for c in cars
            ]
        ],
    )
    assert ap(at_limit, "Car", "bev_R40") == 0.0


# ------------------------------------------------------------------ folders, CLI


def test_folders_split_missing_and_empty_files(tmp_path):
    gt_dir, pred_dir = tmp_path / "label_2", tmp_path / "pred"
    gt_dir.mkdir(), pred_dir.mkdir()
    write_label_file(gt_dir / "000000.txt", spaced("Car", 2))
    write_label_file(gt_dir / "000001.txt", [])
    (pred_dir / "000000.txt").write_text("\n")
    (pred_dir / "000009.txt").write_text("")
    with pytest.raises(DataError, match="000001.txt.*result file not found"):
        read_kitti_folders(gt_dir, pred_dir)
    gts, dts, folders = read_kitti_folders(gt_dir, pred_dir, missing_pred="empty")
    assert [len(g) for g in gts] == [2, 0] and dts == [[], []]
    assert folders.pred_missing == ["000001"] and folders.pred_not_evaluated == ["000009"]
    split = tmp_path / "split.txt"
    split.write_text("000000\n\n")
    assert evaluate_kitti_folders(gt_dir, pred_dir, split=split)[0] == {}  # no detection: nothing evaluated
    (pred_dir / "000000.txt").write_text("Car -1 -1 0 0 0 10 10 1 1 1 0 0 5 0\n")
    with pytest.raises(DataError, match="16 columns"):
        read_kitti_folders(gt_dir, pred_dir, split)


def test_cli_on_the_parity_case(tmp_path, capsys):
    ids = write_parity_case(tmp_path / "case", seed=0, n_frames=8)
    out = tmp_path / "ap.json"
    rc = main(
        [
            "eval",
            "kitti",
            "--gt",
            str(tmp_path / "case" / "label_2"),
            "--pred",
            str(tmp_path / "case" / "results"),
            "--split",
            str(tmp_path / "case" / "split.txt"),
            "--out",
            str(out),
            "--overlaps",
            "loose",
        ]
    )
    assert rc == 0 and "eval kitti: 8 frames" in capsys.readouterr().out and len(ids) == 8
    r = json.loads(out.read_text())
    assert set(r) == {"Car", "Pedestrian", "Cyclist"}
    assert set(r["Car"]) == {f"{m}_{s}" for m in ("bbox", "bev", "3d", "aos") for s in ("R40", "R11")}
    assert set(r["Car"]["3d_R40"]) == {"easy", "moderate", "hard"}
    assert (
        main(["eval", "kitti", "--gt", str(tmp_path), "--pred", str(tmp_path), "--out", str(out), "--classes", "Tram"])
        == 2
    )


# ------------------------------------------------------------------ parity with the devkit port

# mmdetection3d 1.4.0 mmdet3d/evaluation/functional/kitti_utils/eval.py (do_eval with the strict and
# the loose overlap sets, rotate IoU on numba's CUDA simulator) on write_parity_case(seed=0):
# (easy, moderate, hard) per class and metric. On this case its float32 rotate IoU gives no NaN
# (see docs/evaluation.md), and it agrees with this implementation to 4e-14.
PARITY_STRICT = {
    "Car": {
        "bbox_R40": (31.7524, 43.2827, 47.4722),
        "bev_R40": (12.4600, 17.7541, 21.5624),
        "3d_R40": (10.1245, 14.4520, 18.1891),
        "bbox_R11": (36.9169, 43.0789, 46.7034),
        "bev_R11": (13.2211, 19.3849, 22.0428),
        "3d_R11": (10.4233, 15.9923, 20.2107),
        "aos_R40": (31.7277, 43.1364, 47.2731),
        "aos_R11": (36.8939, 42.9541, 46.5343),
    },
    "Pedestrian": {
        "bbox_R40": (53.8986, 56.3165, 60.3795),
        "bev_R40": (10.8369, 17.4865, 23.1886),
        "3d_R40": (9.6412, 16.8037, 21.3968),
        "bbox_R11": (54.7382, 55.2367, 58.4474),
        "bev_R11": (12.2777, 19.8066, 24.7574),
        "3d_R11": (11.1652, 19.1931, 24.0722),
        "aos_R40": (53.0086, 55.8348, 59.9783),
        "aos_R11": (53.9354, 54.8384, 58.0971),
    },
    "Cyclist": {
        "bbox_R40": (56.0519, 65.8656, 72.6043),
        "bev_R40": (22.4082, 25.7561, 33.2689),
        "3d_R40": (21.1013, 24.9586, 32.3344),
        "bbox_R11": (58.0858, 65.2517, 69.2635),
        "bev_R11": (25.1910, 27.6235, 34.5764),
        "3d_R11": (22.8127, 26.8042, 33.6430),
        "aos_R40": (56.0198, 65.4101, 72.2187),
        "aos_R11": (58.0534, 64.8687, 68.9493),
    },
}
PARITY_LOOSE = {
    "Car": {
        "bev_R40": (19.5189, 25.5167, 29.4913),
        "3d_R40": (19.5372, 24.1408, 27.8702),
        "bev_R11": (25.7219, 30.4140, 33.3495),
        "3d_R11": (25.7178, 29.8458, 32.6924),
    },
    "Pedestrian": {
        "bev_R40": (24.4679, 31.3941, 36.5058),
        "3d_R40": (23.6935, 29.6603, 35.6498),
        "bev_R11": (25.5054, 32.2814, 37.5486),
        "3d_R11": (24.6867, 31.6635, 36.8075),
    },
    "Cyclist": {
        "bev_R40": (32.1047, 44.1770, 51.1754),
        "3d_R40": (32.1047, 42.8038, 51.0148),
        "bev_R11": (34.6708, 43.1479, 50.2533),
        "3d_R11": (34.6708, 43.0896, 50.1244),
    },
}
# The same port on the real Point-GNN Car results (frames 1, 2, 4, 5 of kitti_openpcdet_pr653, 8 of
# kitti_reconstructed_from_mmdet3d): few GT, so R40 is small (spec T9).
PARITY_POINTGNN = {
    "bbox_R40": (0.0, 12.5, 12.5),
    "bev_R40": (0.0, 12.5, 12.5),
    "3d_R40": (0.0, 8.75, 8.75),
    "bbox_R11": (9.0909, 18.1818, 18.1818),
    "bev_R11": (9.0909, 18.1818, 18.1818),
    "3d_R11": (0.0, 16.6667, 16.6667),
    "aos_R40": (0.0, 5.4246, 5.4246),
    "aos_R11": (4.1858, 9.4737, 9.4737),
}


def assert_table(result: dict, expected: dict) -> None:
    for metric, values in expected.items():
        got = tuple(result[metric][lvl] for lvl in ("easy", "moderate", "hard"))
        assert got == pytest.approx(values, abs=1e-3), metric


@pytest.fixture(scope="module")
def parity_case(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitti_parity")
    write_parity_case(root, seed=0)
    return root


def test_parity_with_devkit_port_strict_and_loose(parity_case):
    gt_dir, pred_dir = parity_case / "label_2", parity_case / "results"
    gts, dts, _ = read_kitti_folders(gt_dir, pred_dir)
    n_valid = [
        [clean_data(KittiRows.from_frames(gts), KittiRows.from_frames(dts), c, d)[3] for d in range(3)]
        for c in PARITY_STRICT
    ]
    assert min(min(v) for v in n_valid) >= 41  # meaningful R40 at every class and difficulty
    strict = evaluate_kitti(gts, dts)
    loose = evaluate_kitti(gts, dts, KittiEvalParams(overlap_set="loose"))
    for cls in PARITY_STRICT:
        assert_table(strict[cls], PARITY_STRICT[cls])
        assert_table(loose[cls], PARITY_LOOSE[cls])


def test_parity_on_real_pointgnn_results(kitti_roots, pointgnn_dir, tmp_path):
    gt_dir = tmp_path / "label_2"
    gt_dir.mkdir()
    for fid, root in [
        ("000001", "pr653"),
        ("000002", "pr653"),
        ("000004", "pr653"),
        ("000005", "pr653"),
        ("000008", "mmdet3d"),
    ]:
        shutil.copy(kitti_roots[root] / "training" / "label_2" / f"{fid}.txt", gt_dir / f"{fid}.txt")
    result, folders = evaluate_kitti_folders(gt_dir, pointgnn_dir, tmp_path / "ap.json")
    assert folders.frames == ["000001", "000002", "000004", "000005", "000008"] and not folders.pred_not_evaluated
    assert set(result) == {"Car"}
    assert_table(result["Car"], PARITY_POINTGNN)
