"""The report's camera-aware section (issue 12, item 5): the decision CNN with f-normalised ray
channels, the crop's angular size and log(d / s_obj) as inputs against its image-only twin (same
samples, recipe, seed and validation objects): validation, Refine3D on every split, and the
closed set on the detector's boxes (metrics/camaware.json, refine3d.json, closed_set.json)."""

from __future__ import annotations

from .html import esc, missing, num, table

TWIN = ("models/decision.onnx", "decision-cnn-onnx")  # (closed-set spec, Refine3D backend name)
CAMAWARE = ("models/decision_cam.onnx", "decision-cnn-onnx-camaware")
SPLITS = ("standard", "novel_category", "novel_camera", "kitti_real")


def pair(a: dict | None, key: str = "DirAcc", other: str = "FullAcc") -> str:
    return "–" if not a else f"{num(a.get(key))} / {num(a.get(other))}"


def refine3d_rows(r3d: dict | None) -> list[list[str]]:
    rows = []
    for label, (_, name) in (("image-only twin", TWIN), ("camera-aware", CAMAWARE)):
        cells = (r3d or {}).get(name, {})
        rows.append([f"<b>{esc(label)}</b>"] + [pair(cells.get(s)) for s in SPLITS])
    return rows


def closed_set_rows(cs: dict | None) -> list[list[str]]:
    rows = []
    for label, (spec, _) in (("image-only twin", TWIN), ("camera-aware", CAMAWARE)):
        b = (cs or {}).get("backends", {}).get(spec)
        if b is None:
            rows.append([f"<b>{esc(label)}</b>"] + ["–"] * 4)
            continue
        ci, sh, iou = b.get("delta_ci", {}).get("overall"), b.get("shift", {}), b.get("iou_change", {})
        delta = num(b["delta"]["AP3D"], True)
        rows.append(
            [
                f"<b>{esc(label)}</b>",
                f"{delta} [{num(ci['lo'], True)}, {num(ci['hi'], True)}]" if ci else delta,
                pair(sh.get("depth_only_gt_boxes")),
                pair(sh.get("detector_boxes")),
                f"{num(iou.get('improved_pct'))} / {num(iou.get('worsened_pct'))}",
            ]
        )
    return rows


def camaware_section(cam: dict | None, r3d: dict | None, cs: dict | None) -> str:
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
    r3 = table(["model"] + [f"{s} DirAcc / FullAcc" for s in SPLITS], refine3d_rows(r3d))
    closed = table(
        [
            "model",
            "closed-set ΔAP3D [95 % CI]",
            "DirAcc depth-only GT boxes",
            "DirAcc detector boxes",
            "IoU up / down %",
        ],
        closed_set_rows(cs),
    )
    return intro + val + "<h3>Refine3D</h3>" + r3 + "<h3>Refining the detector's boxes</h3>" + closed


__all__ = ["camaware_section"]
