"""Can the tiny VLM learn the REAL task? A probe of the from-scratch recipe's capacity (issue 14).

The "can it see" test shows that the VLM path learns a blatant visual rule; the full-size Stage 2
(2 epochs, vision tower 2 blocks x 64) still answers `<depth_ok>` for everything. This probe trains
the tiny random-init Qwen3-VL through the project's own path (refineany3d.vlm.train Stage 1 + 2,
no CoT: the action tokens are the whole answer) on the real training samples of
`data/samples.parquet` (the full-size `perturb` stage's output), with the vision tower's depth and
width as arguments, then decodes held-out VAL samples through the inference path (VLMRuntime,
constrained decoding) and prints one JSON line: direction accuracy, the predicted and true
direction counts, losses, seconds. `--subset large` keeps only the two large-step classes (closer /
farther by about one object size: the easiest form of the task, two balanced classes); `moving`
all six moving actions; `all` every sample (the 3-way Refine3D direction task, `<depth_ok>` included).

    .venv/bin/python benchmarks/vlm_probe.py [--subset large|moving|all] [--steps 1500]
        [--vision-depth 4] [--vision-hidden 128] [--side 128] [--val 200] [--seed 0] [--cot-share 0.5]
        [--lr 1e-4]
    .venv/bin/python benchmarks/vlm_probe.py --refine3d NAME [--params params.yaml] [--model models/refiner]

`--cot-share S` (> 0) trains that share of the samples on their CoT (data/cot.parquet; the rest answer
with the bare Action line, `vlm.stage2.cot_share`) and also decodes the val samples WITH the CoT.

`--refine3d NAME` trains nothing: it scores the probe run NAME (the model folder its row records,
else --work/s2) on every Refine3D split of params.yaml's `refine3d` section (the
evaluate stage's own test sets, perturbation seed and T_max; the `vlm-nocot` backend, and for a run
trained with CoT the `vlm` backend too, on --cot-cap objects per split; vlm-nocot without a cap) and adds the
headline (DirAcc / FullAcc / DepthErr / n) to that row; with `--model FOLDER` it scores that folder
(e.g. the pipeline's exported models/refiner) as a new row NAME. It reads the TEST
splits: score a configuration once, after its val number, never to choose one.

`--seed` sets the model's initialisation and batch order; the val draw is the same for every seed.
Each run is merged into metrics/vlm_probe.json under its configuration's name. Labelled "tiny
random-init Qwen3-VL trained on CPU - not the paper's model". Val only: no test sample is read.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np

from refineany3d.config import TinyVLMConfig, VLMConfig, VLMRecipeConfig
from refineany3d.io.atomic import atomic_write_json
from refineany3d.vlm.data import load_examples, render_example
from refineany3d.vlm.tokens import get_scheme

LABEL = "tiny random-init Qwen3-VL trained on CPU - not the paper's model"


def keep(example, subset: str) -> bool:
    d, m = int(example.action.direction), int(example.action.magnitude)
    return subset == "all" or (d != 0 and (subset == "moving" or m == 2))


def probe_config(args) -> VLMConfig:
    """The pipeline's from-scratch recipe with the probe's step budget, image side and vision size."""
    recipe = VLMRecipeConfig(max_pixels=args.side * args.side)
    recipe = replace(
        recipe,
        stage1=replace(recipe.stage1, subsample=1.0, max_steps=1),
        stage2=replace(
            recipe.stage2,
            epochs=100.0,
            max_steps=args.steps,
            cot_share=max(args.cot_share, 0.0),
            lr=args.lr or recipe.stage2.lr,
        ),
    )
    tiny = replace(
        TinyVLMConfig(),
        vision_depth=args.vision_depth,
        vision_hidden_size=args.vision_hidden,
        vision_intermediate_size=2 * args.vision_hidden,
    )
    return VLMConfig(
        use_cot=args.cot_share > 0,
        infer_use_cot=False,
        batch_size=8,
        decode_batch_size=20,
        from_scratch=recipe,
        tiny=tiny,
        cpu_threads=args.threads,
        seed=args.seed,
    )


def run_probe(args) -> dict:
    from refineany3d.vlm.runtime import VLMRuntime
    from refineany3d.vlm.train import train_vlm_stage

    scheme = get_scheme("factored")
    cot = args.cot if args.cot_share > 0 else None
    train, counts = load_examples(args.samples, cot, scheme, cot is not None, "train", args.cot_share, args.seed)
    val, _ = load_examples(args.samples, None, scheme, False, split="val")
    train = [e for e in train if keep(e, args.subset)]
    val = [e for e in val if keep(e, args.subset)]
    pick = np.random.default_rng(0).choice(len(val), min(args.val, len(val)), replace=False)  # one draw for every seed
    val = [val[i] for i in sorted(pick)]
    cfg, work, t0 = probe_config(args), Path(args.work), time.perf_counter()
    train_vlm_stage(1, cfg, train, counts, args.crops, work / "s1", corpus=[e.answer for e in train[:2000]])
    s2 = train_vlm_stage(2, cfg, train, counts, args.crops, work / "s2", init_dir=work / "s1")
    rt, images = VLMRuntime.load(work / "s2"), [render_example(e.row, args.crops) for e in val]
    pred = [int(r.action.direction) for r in rt.decode(images, use_cot=False)]
    true = [int(e.action.direction) for e in val]
    row = {
        "label": LABEL,
        "model": str(work / "s2"),
        "subset": args.subset,
        "steps": s2["steps"],
        "vision_depth": args.vision_depth,
        "vision_hidden": args.vision_hidden,
        "side": args.side,
        "seed": args.seed,
        "lr": cfg.from_scratch.stage2.lr,
        "n_train": len(train),
        "n_val": len(val),
        "dir_acc": round(100 * float(np.mean([p == t for p, t in zip(pred, true)])), 2),
        "chance_pct": round(100 * max(Counter(true).values()) / len(true), 2),
        "pred_counts": {str(k): v for k, v in sorted(Counter(pred).items())},
        "true_counts": {str(k): v for k, v in sorted(Counter(true).items())},
        "loss_first": round(float(s2["losses"][0]), 4),
        "loss_last20": round(float(np.mean(s2["losses"][-20:])), 4),
        "seconds": round(time.perf_counter() - t0, 1),
    }
    if cot is not None:
        row.update(cot_share=args.cot_share, with_cot=score_with_cot(rt, val, args.crops, images))
    return row


def score_with_cot(rt, val, crops, images=None) -> dict:
    """The same val samples decoded WITH the CoT (`vlm.evaluate.evaluate_runtime`, in %) and its quality."""
    from refineany3d.vlm.evaluate import evaluate_runtime

    w = evaluate_runtime(rt, val, crops, modes=(True,), max_cot_tokens=160, images=images)["with_cot"]
    return {
        "dir_acc": round(100 * w["dir_acc"], 2),
        "full_acc": round(100 * w["full_acc"], 2),
        "valid_rate": round(w["valid_rate"], 4),
        "cot_quality": w["cot_quality"],
    }


def score_refine3d(model: str, params_path: Path, kind: str = "vlm-nocot", cap: int = 0) -> dict:
    """{split: headline} of the probe model (backend `kind`: vlm-nocot, or vlm = with its CoT) on the
    Refine3D splits of params_path; `cap` > 0 = at most that many objects per split (seeded, all slots)."""
    from refineany3d.config import Params
    from refineany3d.experiments.refine3d import build_test_set, headline, object_subset, score_backend
    from refineany3d.refine.backends import make_decider

    p = Params.from_yaml(params_path)
    cfg, out = p.refine3d, {}
    decider = make_decider(f"{kind}:{model}")
    for split, entries in cfg.splits.items():
        ts = build_test_set(entries, p.filter, p.perturb, cfg.seed, cfg.max_objects)
        out[split] = headline(score_backend(object_subset(ts, cap, cfg.seed), decider, cfg.t_max, progress=True))
        print(f"refine3d {kind} {split}: {out[split]}", flush=True)
    return out


def model_row(folder: Path) -> dict:
    """A row for a model folder trained elsewhere (e.g. the pipeline's models/refiner): its training
    facts from its run.json (steps, seed, whether Stage 2 saw any CoT)."""
    from refineany3d.vlm.export import trained_with_cot
    from refineany3d.vlm.runinfo import read_run_info

    run = read_run_info(folder)
    params = run.get("params") or {}
    return {
        "label": LABEL,
        "model": str(folder),
        "source": "model folder (not trained by this probe)",
        "steps": run.get("steps"),
        "seed": params.get("seed"),
        "recipe": run.get("recipe"),
        "cot_share": (params.get("stage2") or {}).get("cot_share", 1.0) if trained_with_cot(params) else 0.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--subset", default="large", choices=["large", "moving", "all"])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--vision-depth", type=int, default=4)
    ap.add_argument("--vision-hidden", type=int, default=128)
    ap.add_argument("--side", type=int, default=128, help="image side in px (max_pixels = side^2)")
    ap.add_argument("--val", type=int, default=200, help="val samples decoded")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lr", type=float, default=0.0, help="Stage 2 learning rate (0 = the from-scratch recipe's)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cot-share", type=float, default=0.0, help="share of samples trained on their CoT (0 = none)")
    ap.add_argument("--cot", type=Path, default=Path("data/cot.parquet"))
    ap.add_argument("--samples", type=Path, default=Path("data/samples.parquet"))
    ap.add_argument("--crops", type=Path, default=Path("data/crops"))
    ap.add_argument("--work", type=Path, default=Path("runs/vlm_probe"))
    ap.add_argument("--out", type=Path, default=Path("metrics/vlm_probe.json"))
    ap.add_argument("--refine3d", metavar="NAME", help="score the probe run NAME on Refine3D instead of training")
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--cot-cap", type=int, default=200, help="--refine3d with CoT: objects per split at most")
    ap.add_argument("--model", type=Path, help="--refine3d: score this model folder as the new row NAME")
    args = ap.parse_args()
    runs = json.loads(args.out.read_text())["runs"] if args.out.is_file() else {}
    if args.refine3d:
        if args.refine3d not in runs and not args.model:
            ap.error(f"no probe run {args.refine3d!r} in {args.out} (give --model to score another folder)")
        name, row = args.refine3d, runs.get(args.refine3d) or model_row(args.model)
        model = row.get("model") or str(args.work / "s2")
        row["refine3d"] = score_refine3d(model, args.params)
        if row.get("cot_share"):  # trained with CoT: the same model refining with its CoT too
            row["refine3d_cot"] = score_refine3d(model, args.params, "vlm", args.cot_cap)
            row["refine3d_cot_max_objects"] = args.cot_cap
    else:
        row = run_probe(args)
        size = f"d{args.vision_depth}_w{args.vision_hidden}_s{args.side}"
        mix = f"_cot{args.cot_share:g}" if args.cot_share > 0 else ""
        lr = f"_lr{args.lr:g}" if args.lr else ""
        name = f"{args.subset}_{size}_{row['steps']}steps{mix}{lr}_seed{args.seed}"
    runs[name] = row
    atomic_write_json(args.out, {"benchmark": "vlm_probe", "runs": runs}, indent=1)
    print(json.dumps({"benchmark": "vlm_probe", "name": name, **row}))


if __name__ == "__main__":
    main()
