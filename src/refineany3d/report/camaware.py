"""The report's camera-aware section (issue 12, item 5): the decision CNN with f-normalised ray
channels, the crop's angular size and log(d / s_obj) as inputs against its image-only twin (same
samples, recipe, seed and validation objects): validation, Refine3D on every split, and the
closed set on the detector's boxes (metrics/camaware.json, refine3d.json, closed_set.json); beside them
the camera-aware recipe trained with the cross-fitted detector's own boxes mixed in (issue 12, item 2:
metrics/detbox.json, detbox_eval.json), scored by its own stage on the same protocol."""

from __future__ import annotations

from .html import esc, missing, num, table
from .readme import eval_delta, seeds_text

TWIN = ("models/decision.onnx", "decision-cnn-onnx")  # (closed-set spec, Refine3D backend name)
CAMAWARE = ("models/decision_cam.onnx", "decision-cnn-onnx-camaware")
SPLITS = ("standard", "novel_category", "novel_camera", "kitti_real")


def pair(a: dict | None, key: str = "DirAcc", other: str = "FullAcc") -> str:
    return "–" if not a else f"{num(a.get(key))} / {num(a.get(other))}"


DETBOX = "camera-aware + detector boxes"
SCENE = "camera-aware + detector boxes + scene inputs"


def refine3d_rows(r3d: dict | None, det_eval: dict | None = None, scene_eval: dict | None = None) -> list[list[str]]:
    rows = []
    for label, (_, name) in (("image-only twin", TWIN), ("camera-aware", CAMAWARE)):
        cells = (r3d or {}).get(name, {})
        rows.append([f"<b>{esc(label)}</b>"] + [pair(cells.get(s)) for s in SPLITS])
    for label, ev in ((DETBOX, det_eval), (SCENE, scene_eval)):
        if label == DETBOX or ev:
            cells = ((ev or {}).get("refine3d") or {}).get("splits", {})
            rows.append([f"<b>{esc(label)}</b>"] + [pair(cells.get(s)) for s in SPLITS])
    return rows


def closed_set_row(label: str, b: dict | None) -> list[str]:
    """One model's closed-set cells: ΔAP3D [CI], DirAcc on GT / detector boxes, IoU up / down."""
    if b is None:
        return [f"<b>{esc(label)}</b>"] + ["–"] * 4
    ci, sh, iou = b.get("delta_ci", {}).get("overall"), b.get("shift", {}), b.get("iou_change", {})
    delta = num(b["delta"]["AP3D"], True)
    return [
        f"<b>{esc(label)}</b>",
        f"{delta} [{num(ci['lo'], True)}, {num(ci['hi'], True)}]" if ci else delta,
        pair(sh.get("depth_only_gt_boxes")),
        pair(sh.get("detector_boxes")),
        f"{num(iou.get('improved_pct'))} / {num(iou.get('worsened_pct'))}",
    ]


def closed_set_rows(cs: dict | None, det_eval: dict | None = None, scene_eval: dict | None = None) -> list[list[str]]:
    backends = (cs or {}).get("backends", {})
    rows = [
        closed_set_row(label, backends.get(spec))
        for label, (spec, _) in (("image-only twin", TWIN), ("camera-aware", CAMAWARE))
    ]
    for label, ev in ((DETBOX, det_eval), (SCENE, scene_eval)):
        if label == DETBOX or ev:
            rows.append(closed_set_row(label, (ev or {}).get("closed_set")))
            gated = (ev or {}).get("closed_set_gated")
            rows += [closed_set_row(f"{label}, val gate per sub-dataset", gated)] if gated else []
    return rows


def scene_intro(
    sc: dict | None, samples: dict | None, seeds: dict | None = None, gated: dict | None = None, ev: dict | None = None
) -> str:
    """What the fourth row is: the scene inputs, how often they point the label's way."""
    if sc is None:
        return ""
    agree = (samples or {}).get("fused_direction_agrees_with_label")
    return (
        "<p>Fourth row: the same detector-box recipe with the scene fusion's opinions as further numbers "
        "(the fused depth, the detector's, the two ground-plane depths with their sds, -log score, the plane "
        "fit's consistency; each relative to the judged box, from the image's other detector boxes under the "
        "val-fitted fusion calibration, which the model carries). "
        + (f"On the training states the fused depth points the way of the best-IoU move for {num(agree)} % of "
           "the moving labels. " if agree is not None else "")
        + f"Val DirAcc / FullAcc {pair(sc['train']['best'])} (the twins' validation objects have no scene). "
        "Stage <code>evaluate_scenecnn</code>, same protocol."
        + (esc(seeds_text(seeds, "scenecnn_seeds.json", eval_delta(ev))) if seeds else "")
        + (" Each seed behind its own val gate:"
           + esc(seeds_text(gated, "scenecnn_seed_gates.json", eval_delta(ev, "closed_set_gated"))) if gated else "")
        + "</p>"
    )  # fmt: skip


def detbox_intro(det: dict | None) -> str:
    """What the third row is: the mix-in's size and share, its own validation numbers."""
    if det is None:
        return "<p class='note'>metrics/detbox.json is missing: the detector-box row stays empty.</p>"
    best = det["train"]["best"]
    return (
        "<p>Third row: the camera-aware recipe with the cross-fitted detector's own TRAIN boxes mixed in "
        f"({det['detbox_rows']} rows, share {num(det['share'])} of each batch; each matched box and six copies "
        "moved along its ray, the crop built from the detector's 2D box as at inference, the label the action "
        f"with the largest 3D-IoU gain, ok unless it gains over {num(det['label_margin'])}); "
        f"val DirAcc / FullAcc {pair(best)} on the twins' validation objects. One seed; its closed set and "
        "Refine3D come from stage <code>evaluate_detbox</code>, same test files and bootstrap.</p>"
    )


def camaware_section(
    cam: dict | None,
    r3d: dict | None,
    cs: dict | None,
    det: dict | None = None,
    det_eval: dict | None = None,
    det_seeds: dict | None = None,
    scene: dict | None = None,
    scene_eval: dict | None = None,
    scene_samples: dict | None = None,
    scene_seeds: dict | None = None,
    scene_seed_gates: dict | None = None,
) -> str:
    if cam is None:
        return missing("metrics/camaware.json")
    twin, best = cam.get("image_only_twin") or {}, cam["train"]["best"]
    intro = (
        "<p>The decision CNN (the CPU stand-in for the VLM) with the camera as input, as CAM-Convs do: two "
        "ray-direction channels per pixel from K and the crop transform (f-normalised, so the Novel Camera split "
        "stays honest), and the crop's angular size and log(d / s_obj) as numbers "
        f"(<code>{esc(', '.join(cam['context']))}</code>). It is the image-only model's paired twin: same samples, "
        f"recipe ({esc(cam['epochs'])} epochs), seed and validation objects. One seed each.</p>"
    )
    val = table(
        ["model", "val DirAcc / FullAcc"],
        [["<b>image-only twin</b>", pair(twin)], ["<b>camera-aware</b>", pair(best)]],
    )
    r3 = table(["model"] + [f"{s} DirAcc / FullAcc" for s in SPLITS], refine3d_rows(r3d, det_eval, scene_eval))
    closed = table(
        [
            "model",
            "closed-set ΔAP3D [95 % CI]",
            "DirAcc depth-only GT boxes",
            "DirAcc detector boxes",
            "IoU up / down %",
        ],
        closed_set_rows(cs, det_eval, scene_eval),
    )
    seeds = f"<p>{esc(seeds_text(det_seeds, seed0=eval_delta(det_eval)).strip())}</p>" if det_seeds else ""
    scene_p = scene_intro(scene, scene_samples, scene_seeds, scene_seed_gates, scene_eval)
    head = intro + detbox_intro(det) + seeds + scene_p + val
    return head + "<h3>Refine3D</h3>" + r3 + "<h3>Refining the detector's boxes</h3>" + closed


__all__ = ["camaware_section"]
