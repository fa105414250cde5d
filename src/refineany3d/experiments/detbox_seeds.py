"""Further training seeds of the detector-box decision CNN (stage `detbox_seeds`; issue 12's protocol:
3 seeds of the decision model, a gain counting only where every seed is positive).

Each seed of `detbox.extra_seeds` trains the same recipe as stage train_detbox (the camera-aware
CNN with the cross-fitted detector-box samples mixed in at detbox.share) with `decision.seed` set
to it: a new initialisation, batch order, mix-in draw and validation split of the train objects.
Each is scored once on the closed set (the same test files and bootstrap as evaluate_detbox); seed
0 is read from evaluate_detbox's record, not scored again. Refine3D is not run per seed. With
`scene` (the scene_samples folder and the fusion calibration; stage scenecnn_seeds) the seeds are of
the scene-aware recipe (experiments.scenecnn) instead, seed 0 from evaluate_scenecnn.

    python -m stages.detbox_seeds --samples data/samples.parquet --crops data/crops --detbox data/detbox \
        --detections data/detections --seed0 metrics/detbox_eval.json --seed0-train metrics/detbox.json \
        --models models/decision_det_seeds --out data/detbox_seeds --metrics metrics/detbox_seeds.json
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .detbox import fit_detbox, read_detbox
from .detbox_eval import score_closed_set

ROW_KEYS = ("backend", "delta", "delta_ci", "depth_after", "iou_change", "termination")


def train_seed(
    params, samples: Path, crops: Path, extra, seed: int, model_dir: Path, progress: bool, fusion: dict | None = None
) -> dict:
    """One seed of the train_detbox recipe (detbox.fit_detbox; `fusion`: with scene inputs) ->
    model_dir/seed<s>/; its val result."""
    run = fit_detbox(
        params,
        samples,
        crops,
        extra,
        model_dir / f"seed{seed}",
        progress,
        seed,
        fusion=fusion,
    )
    best = {k: run["best"][k] for k in ("epoch", "DirAcc", "FullAcc")}
    return {"seed": seed, "onnx": str(model_dir / f"seed{seed}.onnx"), "val": best, "seconds": run["seconds"]}


def export_seed(params, samples: Path, crops: Path, trained: dict) -> dict:
    """The seed's checkpoint -> its ONNX file (parity-checked); adds `parity` to its record."""
    from ..decision.export import export_decision

    run_dir = Path(trained["onnx"]).with_suffix("")
    exp = export_decision(params.export, run_dir, samples, Path(trained["onnx"]), None, run_dir / "export.json", crops)
    return {**trained, "parity": exp["parity"]["passed"]}


def seed_summary(rows: dict[int, dict]) -> dict:
    """Mean / sd / min / max of ΔAP3D over the seeds, and per sub-dataset how many seeds go up / down."""
    d = np.array([r["delta"]["AP3D"] for r in rows.values()])
    names = next(iter(rows.values()))["delta"]["per_dataset"]
    per = {}
    for n in names:
        v = [r["delta"]["per_dataset"][n] for r in rows.values()]
        per[n] = {"up": sum(x > 0 for x in v), "zero": sum(x == 0 for x in v), "down": sum(x < 0 for x in v)}
    return {
        "seeds": sorted(rows),
        "mean": round(float(d.mean()), 2),
        "sd": round(float(d.std(ddof=1)), 2) if len(d) > 1 else None,
        "min": round(float(d.min()), 2),
        "max": round(float(d.max()), 2),
        "per_dataset": per,
        "gain_on_every_seed": bool((d > 0).all() and all(p["down"] == 0 for p in per.values())),
    }


def run_detbox_seeds(
    params,
    samples: Path,
    crops: Path,
    detbox: Path,
    det_dir: Path,
    seed0: Path,
    seed0_train: Path,
    model_dir: Path,
    out: Path,
    progress: bool = True,
    scene: tuple[Path, Path] | None = None,
) -> dict:
    """Train every extra seed, score them on the closed set, join seed 0's record -> the summary record.
    `scene` = (scene_samples folder, fusion calibration): the seeds of the scene-aware recipe."""
    base = params.decision.seed
    # every seed trains before any export: DataLoader workers forked after onnxruntime has started can hang
    seeds = params.detbox.extra_seeds
    extra, fusion, model = read_detbox(detbox), None, "decision-cnn trained on detector boxes (stand-in for the VLM)"
    if scene is not None:
        from ..refine.fusion import FusionModel
        from .scenecnn import MODEL_NAME, read_scene_samples

        extra = read_scene_samples(scene[0], Path(detbox) / "crops")
        fusion, model = FusionModel.load(scene[1]).to_json(), MODEL_NAME
    trained = [train_seed(params, samples, crops, extra, s, Path(model_dir), progress, fusion) for s in seeds]
    trained = [export_seed(params, samples, crops, t) for t in trained]
    specs = [t["onnx"] for t in trained]
    _, scored = score_closed_set(params, specs, Path(det_dir), Path(out), progress, ROW_KEYS, gallery=0)
    ev, tr = json.loads(Path(seed0).read_text()), json.loads(Path(seed0_train).read_text())
    rows = {base: {k: ev["closed_set"][k] for k in ROW_KEYS if k in ev["closed_set"]}}
    rows.update({t["seed"]: scored[t["onnx"]] for t in trained})
    val = {base: tr["train"]["best"], **{t["seed"]: t["val"] for t in trained}}
    return {
        "model": model,
        "closed_set": {str(s): r for s, r in rows.items()},
        "val": {str(s): v for s, v in val.items()},
        "trained": trained,
        "summary": seed_summary(rows),
        "note": f"seed {base} = stages train_detbox / evaluate_detbox (not scored again); the others trained here with "
        "decision.seed set to them (init, batch order, mix-in draw and val split change); closed set only",
    }


def gate_seeds(params, seeds: Path, seed0: Path, det_dir: Path, out: Path, progress: bool = True) -> dict:
    """The seeds of a seeds record (stage detbox_seeds / scenecnn_seeds) behind gates of their own: each
    extra seed's per-sub-dataset val gate (gate.calibrate_gate_by_dataset, the VAL split only) ->
    out/seed<s>.gate.json, then its gated row scored once on the closed set; seed decision.seed's gated
    row read from its evaluate record (`closed_set_gated`, stage evaluate_detbox / evaluate_scenecnn)."""
    from ..detector.train import expand_globs
    from ..errors import DataError
    from ..io.atomic import atomic_write_json
    from .closed_set import load_predictions
    from .common import TestSet
    from .gate import calibrate_gate_by_dataset

    rec, ev = json.loads(Path(seeds).read_text()), json.loads(Path(seed0).read_text())
    if not ev.get("closed_set_gated"):
        raise DataError(seed0, None, "no gated row for seed 0 (run its calibrate_gate stage, then its evaluate stage)")
    e, out = params.experiments, Path(out)
    val = TestSet.load(expand_globs(params.detector.val), params.detector.image_root)
    preds = load_predictions(val, Path(det_dir))
    specs, gates = {}, {}
    for t in rec["trained"]:
        g = calibrate_gate_by_dataset(
            t["onnx"],
            val,
            preds,
            e.t_max,
            e.chunk,
            threads=e.threads,
            n_boot=params.scene.n_boot,
            seed=params.scene.seed,
        )
        path = out / f"seed{t['seed']}.gate.json"
        atomic_write_json(path, g, indent=1)
        specs[t["seed"]] = f"gated:{t['onnx']}@{path}"
        gates[str(t["seed"])] = {k: g[k] for k in ("tau_by_dataset", "never_move", "val_delta_ci")}
    _, scored = score_closed_set(params, list(specs.values()), Path(det_dir), out, progress, ROW_KEYS, gallery=0)
    rows = {params.decision.seed: {k: ev["closed_set_gated"][k] for k in ROW_KEYS if k in ev["closed_set_gated"]}}
    rows.update({s: scored[sp] for s, sp in specs.items()})
    return {
        "model": rec.get("model"),
        "closed_set": {str(s): r for s, r in rows.items()},
        "gates": gates,
        "summary": seed_summary(rows),
        "note": f"every seed behind its own per-sub-dataset gate fitted on val; seed {params.decision.seed}'s gated "
        "row from its evaluate stage (not scored again), the others scored once here",
    }


__all__ = ["export_seed", "gate_seeds", "run_detbox_seeds", "seed_summary", "train_seed"]
