"""The Refine3D benchmark (paper §5.1, App. "Refine3D Benchmark Details").

Test samples come from a dataset's GT boxes with the training set's perturbation protocol:
every annotation that passes the annotation filter (the `filter` params, as in training) gets
its fixed 336x336 crop (1.5x margin around its 2D footprint) and ONE sample per perturbation
slot (stratified: each of the 9 slots equally represented), the GT box moved along its ray by
dz = r * s_obj with r drawn in the slot's range from an RNG seeded by (seed, ann_id). A draw
whose wireframe is behind the camera or degenerate is redrawn up to `perturb.max_attempts`
times, then the sample is a reject (counted: annotations in = used + filtered out; samples =
kept + rejected).

Scores of a backend (refineany3d.refine.backends):
* DirAcc  - % of samples whose FIRST-step direction equals the target's.
* FullAcc - % whose first-step action equals the target action (an ok target is right when the
            direction is ok: <depth_ok> carries no magnitude).
* DepthErr - after the refinement loop (T_max): mean |d - d*| / s_obj.
plus the 7x7 action and 3x3 direction confusion matrices (rows = target, columns = predicted).

Scene rounds. A backend that reads the scene and not the image (scene fusion, the scene regressor,
the gain head: a `prepare_image` hook and needs_image False) would never move a lone perturbed box,
so it is scored on whole images instead: in round r (one per slot) every eligible object of an
image enters at once with its sample of slot (r + offset_k) mod 9 (offset_k seeded by (seed,
ann_id)), so its neighbours are perturbed independently of it, each by one of its own draws, and
every sample is scored exactly once. The backend fits its ground plane from these perturbed
boxes (leave-one-out, as at inference), with `refine3d.scene_score` as every box's detector
score. A visual backend (the CNN, also the scene-aware one, and the VLM) sees its crop alone, as
the paper's benchmark defines.

    refineany3d bench refine3d --dataset F.json --image-root D --model PATH|BACKEND --out R.json [--seed S]

The `evaluate` stage runs `evaluate_refine3d` for every backend on every configured split.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..actions import SLOTS, Action
from ..cliargs import non_negative_int, positive_int, unit_interval
from ..config import FilterConfig, PerturbConfig
from ..errors import DataError

# The metrics of one decision step live on the package's low floor (refineany3d.eval.decisions),
# where the decision model's training and export read them too; re-exported here.
from ..eval.decisions import ACTION_LABELS, TOKEN_TO_ACTION, first_step_metrics  # noqa: E402
from ..geometry.box import Box3D
from ..io.atomic import atomic_write_json
from ..render import CropTransform, crop_image


def depth_error(final_depths: np.ndarray, gt_depths: np.ndarray, s_obj: np.ndarray) -> float:
    """Mean |d - d*| / s_obj over samples."""
    return float(np.mean(np.abs(np.asarray(final_depths) - np.asarray(gt_depths)) / np.asarray(s_obj)))


# ---------------------------------------------------------------- test samples


@dataclass
class TestObject:
    """One eligible GT annotation and how to build its fixed crop (the image and the transform:
    the crop itself is built when a scoring chunk needs it, so memory does not grow with the
    objects of a split or of one image)."""

    ann_id: int
    gt: Box3D
    K: np.ndarray  # (3, 3)
    image_path: str
    transform: CropTransform
    box2d: np.ndarray  # (4,) the 2D footprint the crop is built around (tight box when set)
    category: str
    image_size: tuple[int, int]
    dataset: str = ""  # the sub-dataset's name (info.name), the key of per-dataset calibrations


@dataclass
class TestSample:
    obj: int  # index into TestSet.objects
    slot: int
    r: float
    box: Box3D  # the perturbed box
    target: Action


@dataclass
class TestSet:
    objects: list[TestObject] = field(default_factory=list)
    samples: list[TestSample] = field(default_factory=list)
    accounting: dict = field(default_factory=dict)
    rejects: list[dict] = field(default_factory=list)


def eligible_annotations(dataset: str | Path, image_root: str | Path, filter_cfg: FilterConfig):
    """The annotations that pass the training filter (a pyarrow table) and the filter's rejects."""
    from ..curation.filter import filter_files

    result = filter_files([Path(dataset)], image_root, filter_cfg)
    return result.kept, result.rejects


def subset_rows(ann_ids: np.ndarray, max_objects: int, seed: int) -> np.ndarray:
    """Row indices of at most max_objects annotations (seeded; all when 0), in input order."""
    if not max_objects or len(ann_ids) <= max_objects:
        return np.arange(len(ann_ids))
    return np.sort(np.random.default_rng(seed).choice(len(ann_ids), max_objects, replace=False))


def load_rgb(path: Path, row: dict | None = None) -> np.ndarray:
    """The image, checked (refineany3d.imagefile); with an annotation row, against its dataset
    record's width x height."""
    from ..imagefile import read_rgb

    if row is None:
        return read_rgb(path)
    record = {"id": row.get("image_id"), "file_path": row["file_path"], "width": row["width"], "height": row["height"]}
    return read_rgb(path, record, row.get("source_file"))


def build_objects(kept, rows: np.ndarray, perturb_cfg: PerturbConfig) -> tuple[list[TestObject], list[dict]]:
    """Fixed crops (the perturb stage's: around bbox2D_tight, else bbox2D_proj) of the chosen
    annotations, each image read once; invalid annotations -> rejects."""
    from ..curation.perturb import annotation_geometry, crop_box

    table = kept.take(rows).to_pylist()
    by_image: dict[str, list[dict]] = {}
    for row in table:
        by_image.setdefault(str(Path(row["image_root"]) / row["file_path"]), []).append(row)
    objects, rejects = [], []
    for path, group in by_image.items():
        load_rgb(Path(path), group[0])  # a missing, unreadable or mis-sized image fails here, before any scoring
        for row in group:
            try:
                gt, K, t = annotation_geometry(row, perturb_cfg)
            except ValueError as e:  # GeometryError is a ValueError
                rejects.append({"ann_id": int(row["ann_id"]), "slot": -1, "reason": f"invalid annotation: {e}"})
                continue
            objects.append(
                TestObject(
                    int(row["ann_id"]),
                    gt,
                    K,
                    path,
                    t,
                    crop_box(row),
                    row["category_name"],
                    (int(row["width"]), int(row["height"])),
                    str(row.get("dataset") or ""),
                )
            )
    return objects, rejects


def perturb_object(obj: TestObject, seed: int, cfg: PerturbConfig) -> tuple[list[tuple[int, float, Box3D]], list[dict]]:
    """One (slot, r, box) per slot with the perturb stage's own draw (RNG seeded by (seed, ann_id));
    a slot without a valid draw in max_attempts -> a reject with the reason."""
    from ..curation.perturb import annotation_rng, draw_slot

    rng = annotation_rng(seed, obj.ann_id)
    out, rejects = [], []
    for slot in SLOTS:
        draw = draw_slot(slot, obj.gt, obj.K, obj.transform, rng, cfg)
        if isinstance(draw, str):
            rejects.append({"ann_id": obj.ann_id, "slot": slot.index, "reason": draw})
        else:
            out.append((slot.index, draw.r, draw.box))
    return out, rejects


def excluded_categories(entry: dict) -> set[str]:
    """Category names a split entry leaves out: its `exclude_categories` list, where the word
    "novel" stands for the dataset file's own novel categories (`synth.novel_categories`)."""
    names = set(entry.get("exclude_categories", []))
    if "novel" in names:
        from ..io.omni3d import read_json

        names.discard("novel")
        raw = read_json(entry["dataset"])
        names |= set((raw.get("synth") or {}).get("novel_categories", []))
    return names


def drop_categories(kept, names: set[str]):
    """The kept table without rows of these categories, and how many rows that removed."""
    if not names:
        return kept, 0
    import pyarrow as pa
    import pyarrow.compute as pc

    keep = pc.invert(pc.is_in(kept.column("category_name"), value_set=pa.array(sorted(names))))
    out = kept.filter(keep)
    return out, len(kept) - len(out)


def build_test_set(
    entries: Sequence[dict], filter_cfg: FilterConfig, perturb_cfg: PerturbConfig, seed: int = 0, max_objects: int = 0
) -> TestSet:
    """Test samples of one split from its datasets: [{dataset, image_root[, exclude_categories]}, ...]."""
    ts = TestSet()
    acc = Counter()
    filtered = Counter()
    for entry in entries:
        kept, rejected = eligible_annotations(entry["dataset"], entry["image_root"], filter_cfg)
        acc["annotations_in"] += len(kept) + len(rejected)
        filtered.update(reason.split(" ")[0] for reason in rejected.column("reason").to_pylist())
        kept, n_excluded = drop_categories(kept, excluded_categories(entry))
        acc["excluded_category"] += n_excluded
        rows = subset_rows(np.asarray(kept.column("ann_id").to_pylist()), max_objects, seed)
        acc["eligible"] += len(kept)
        base = len(ts.objects)
        objects, rejected_objects = build_objects(kept, rows, perturb_cfg)
        ts.objects += objects
        ts.rejects += rejected_objects
        for k, obj in enumerate(ts.objects[base:], start=base):
            drawn, rej = perturb_object(obj, seed, perturb_cfg)
            ts.samples += [TestSample(k, s, r, box, SLOTS[s].action) for s, r, box in drawn]
            ts.rejects += rej
    n_obj_rej = sum(1 for r in ts.rejects if r["slot"] < 0)
    acc.update(
        objects=len(ts.objects),
        objects_rejected=n_obj_rej,
        samples=len(ts.samples),
        samples_rejected=len(ts.rejects) - n_obj_rej,
    )
    ts.accounting = {
        **acc,
        "filtered_out": acc["annotations_in"] - acc["eligible"] - acc["excluded_category"],
        "not_sampled": acc["eligible"] - len(ts.objects) - n_obj_rej,
        "filter_reasons": dict(filtered),
    }
    return ts


# ---------------------------------------------------------------- scoring


class CropCache:
    """The crop of each object, built from its image; the last image decoded is kept, since
    samples come in object order and objects in image order."""

    def __init__(self):
        self.path, self.rgb = None, None

    def crop(self, obj: TestObject) -> np.ndarray:
        if obj.image_path != self.path:
            self.path, self.rgb = obj.image_path, load_rgb(Path(obj.image_path))
        return crop_image(self.rgb, obj.transform)  # (S, S, 3)


def refine_objects_of(ts: TestSet, samples: Sequence[TestSample], cache: CropCache):
    """RefineObjects of some samples, each object's crop built once and shared by its samples."""
    crops: dict[int, np.ndarray] = {}
    out = []
    for s in samples:
        if s.obj not in crops:
            crops[s.obj] = cache.crop(ts.objects[s.obj])
        out.append(sample_object(ts, s, crops[s.obj], dataset=ts.objects[s.obj].dataset))
    return out


def sample_object(ts: TestSet, s: TestSample, crop: np.ndarray | None, **extra):
    """The RefineObject of one sample: its perturbed box on its object's geometry (`extra`: score,
    dataset, ... for a scene round)."""
    from ..refine.loop import RefineObject

    o = ts.objects[s.obj]
    return RefineObject(s.box, o.K, crop, o.transform, o.box2d, o.category, o.gt.depth, o.image_size, **extra)


def scene_aware(decider) -> bool:
    """A backend that reads the scene and not the image: scored in scene rounds (module docstring)."""
    from ..refine.loop import needs_image

    return hasattr(decider, "prepare_image") and not needs_image(decider)


def scene_rounds(ts: TestSet, seed: int) -> list[list[int]]:
    """Sample indices grouped into scenes: per image and round r, each object's sample of slot
    (r + offset_k) mod 9 (offset_k seeded by (seed, ann_id)); an object whose slot of the round was
    rejected sits that round out. Every sample lies in exactly one round."""
    index = {(s.obj, s.slot): i for i, s in enumerate(ts.samples)}
    by_image: dict[str, list[int]] = {}
    for k in sorted({s.obj for s in ts.samples}):
        by_image.setdefault(ts.objects[k].image_path, []).append(k)
    rounds = []
    for objs in by_image.values():
        offset = {k: int(np.random.default_rng([seed, ts.objects[k].ann_id]).integers(len(SLOTS))) for k in objs}
        for r in range(len(SLOTS)):
            keys = [(k, (r + offset[k]) % len(SLOTS)) for k in objs]
            picked = [index[key] for key in keys if key in index]
            if picked:
                rounds.append(picked)
    return rounds


def refine_in_scenes(ts: TestSet, decider, t_max: int, score: float, seed: int, progress: bool) -> list:
    """The loop's results of every sample (in sample order), image round by image round, each
    round's objects prepared together (the backend's plane fit) before the loop moves them."""
    from tqdm import tqdm

    from ..refine.loop import refine_images

    rounds = scene_rounds(ts, seed)

    def scene(i: int):  # no crop: a scene backend never renders
        s = ts.samples[i]
        return sample_object(ts, s, None, score=score, dataset=ts.objects[s.obj].dataset)

    images = ((None, [(i, scene(i)) for i in idx]) for idx in rounds)
    with tqdm(total=len(ts.samples), desc=f"refine3d {decider.name} (scene rounds)", disable=not progress) as bar:
        return refine_images(images, decider, len(ts.samples), t_max=t_max, bar=bar)


def refine_alone(ts: TestSet, decider, t_max: int, chunk: int, progress: bool) -> list:
    """The loop's results of every sample (in sample order), `chunk` samples (their crops) at a time."""
    from tqdm import tqdm

    from ..refine.loop import refine_objects

    results, cache = [], CropCache()
    for i in tqdm(
        range(0, len(ts.samples), chunk), desc=f"refine3d {decider.name}", unit="chunk", disable=not progress
    ):
        results += refine_objects(refine_objects_of(ts, ts.samples[i : i + chunk], cache), decider, t_max=t_max)
    return results


def score_backend(
    ts: TestSet,
    decider,
    t_max: int = 2,
    chunk: int = 512,
    progress: bool = False,
    keep_first: bool = False,
    scene_score: float | None = None,
    seed: int = 0,
) -> dict:
    """Run the loop on every sample: first-step metrics, DepthErr, per-slot accuracy, timing; with
    keep_first, also every sample's first action (`first_actions`, for paired comparisons). With a
    `scene_score`, a scene-aware backend (`scene_aware`) is scored in scene rounds (seeded by `seed`)."""
    t0 = time.perf_counter()
    scenes = scene_score is not None and scene_aware(decider)
    if scenes:
        results = refine_in_scenes(ts, decider, t_max, scene_score, seed, progress)
    else:
        results = refine_alone(ts, decider, t_max, chunk, progress)
    gt_depths = [ts.objects[s.obj].gt.depth for s in ts.samples]
    seconds = time.perf_counter() - t0
    first = [TOKEN_TO_ACTION[r.tokens[0]] for r in results]
    targets = [s.target for s in ts.samples]
    m = first_step_metrics(first, targets)
    m["DepthErr"] = (
        round(
            depth_error([r.box.depth for r in results], gt_depths, [ts.objects[s.obj].gt.s_obj for s in ts.samples]), 4
        )
        if results
        else float("nan")
    )
    m["per_slot_FullAcc"] = per_slot_accuracy(ts, first)
    m["per_class"] = per_class_accuracy(ts, first)
    m["mean_calls"] = round(float(np.mean([r.n_calls for r in results])), 3) if results else 0.0
    m["seconds"] = round(seconds, 2)
    if scenes:
        m["scene_rounds"], m["scene_score"] = True, scene_score
    if keep_first:
        m["first_actions"] = first
    return m


def per_slot_accuracy(ts: TestSet, first: Sequence[Action]) -> dict:
    out = {}
    for slot in SLOTS:
        hits = [first[i] == s.target for i, s in enumerate(ts.samples) if s.slot == slot.index]
        out[str(slot.index)] = round(100.0 * float(np.mean(hits)), 1) if hits else None
    return out


KITTI_CLASSES = {"car": "Car", "pedestrian": "Pedestrian", "cyclist": "Cyclist"}  # else "other"


def per_class_accuracy(ts: TestSet, first: Sequence[Action]) -> dict:
    """DirAcc / FullAcc / n per KITTI class (Car / Pedestrian / Cyclist / other) of the samples."""
    groups: dict[str, list[int]] = {}
    for i, s in enumerate(ts.samples):
        groups.setdefault(KITTI_CLASSES.get(ts.objects[s.obj].category, "other"), []).append(i)
    out = {}
    for name in ("Car", "Pedestrian", "Cyclist", "other"):
        idx = groups.get(name, [])
        if idx:
            m = first_step_metrics([first[i] for i in idx], [ts.samples[i].target for i in idx])
            out[name] = {"DirAcc": m["DirAcc"], "FullAcc": m["FullAcc"], "n": m["n"]}
    return out


def headline(m: dict) -> dict:
    """The numbers of metrics/refine3d.json: DirAcc, FullAcc, DepthErr, n, and the per-class rows."""
    return {
        "DirAcc": m["DirAcc"],
        "FullAcc": m["FullAcc"],
        "DepthErr": m["DepthErr"],
        "n": m["n"],
        "per_class": m.get("per_class", {}),
    }


# ---------------------------------------------------------------- the CLI benchmark and the stage


def run_refine3d(
    dataset: str | Path,
    image_root: str | Path,
    spec: str,
    out: str | Path,
    seed: int = 0,
    t_max: int = 2,
    max_objects: int = 0,
    threads: int = 2,
    filter_cfg: FilterConfig | None = None,
    perturb_cfg: PerturbConfig | None = None,
    scene_score: float = 0.5,
) -> dict:
    """`refineany3d bench refine3d`: one backend on one dataset -> a JSON report (a scene-aware
    backend in scene rounds, every box with the detector score `scene_score`)."""
    from ..refine.backends import make_decider

    decider = make_decider(spec, threads=threads, seed=seed)
    ts = build_test_set(
        [{"dataset": str(dataset), "image_root": str(image_root)}],
        filter_cfg or FilterConfig(),
        perturb_cfg or PerturbConfig(),
        seed,
        max_objects,
    )
    if not ts.samples:
        raise DataError(dataset, None, f"no test samples: {ts.accounting}")
    m = score_backend(ts, decider, t_max, progress=True, scene_score=scene_score, seed=seed)
    report = {
        "benchmark": "refine3d",
        "backend": decider.name,
        "spec": spec,
        "dataset": str(dataset),
        "seed": seed,
        "t_max": t_max,
        **m,
        "accounting": ts.accounting,
        "rejects": ts.rejects,
        "action_labels": ACTION_LABELS,
    }
    atomic_write_json(out, report, indent=2)
    return report


def add_bench(sub):
    """`refineany3d bench ...`: returns the bench sub-parsers so other benchmarks can join."""
    bench = sub.add_parser("bench", help="benchmarks").add_subparsers(dest="bench", required=True)
    b = bench.add_parser("refine3d", help="Refine3D: DirAcc / FullAcc / DepthErr of a backend on perturbed GT boxes")
    b.add_argument("--dataset", type=Path, required=True, help="Omni3D dataset JSON whose GT boxes are perturbed")
    b.add_argument("--image-root", type=Path, required=True)
    b.add_argument("--model", required=True, help="model path (.onnx, .pt, run folder) or backend name")
    b.add_argument("--out", type=Path, required=True)
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--t-max", type=positive_int, default=2)
    b.add_argument("--max-objects", type=non_negative_int, default=0, help="at most this many annotations (0 = all)")
    b.add_argument("--threads", type=positive_int, default=2)
    b.add_argument("--params", type=Path, help="take the filter / perturb thresholds from this params.yaml")
    b.add_argument(
        "--scene-score",
        type=unit_interval,
        default=0.5,
        help="a scene-aware, non-visual backend (fusion:, regressor:, gainhead:) is scored on whole images, every "
        "box perturbed at once and given this detector score (default 0.5, refine3d.scene_score)",
    )
    b.set_defaults(func=cli_refine3d)
    return bench


def read_params(path: Path) -> tuple[FilterConfig, PerturbConfig]:
    """The filter / perturb sections of a params.yaml; a DataError naming the file when it is
    missing, not YAML, or not a valid params file."""
    import yaml

    from ..config import Params

    if not path.is_file():
        raise DataError(path, None, "params file not found")
    try:
        p = Params.from_yaml(path)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1} column {mark.column + 1}" if mark is not None else None
        raise DataError(path, where, f"not valid YAML: {getattr(e, 'problem', None) or e}") from None
    except UnicodeDecodeError:
        raise DataError(path, None, "not a UTF-8 text file") from None
    except (ValueError, TypeError, KeyError, AttributeError) as e:
        raise DataError(path, None, f"not a valid params file: {e}") from None
    return p.filter, p.perturb


def cli_refine3d(args) -> str:
    filter_cfg = perturb_cfg = None
    if args.params:
        filter_cfg, perturb_cfg = read_params(args.params)
    r = run_refine3d(
        args.dataset,
        args.image_root,
        args.model,
        args.out,
        args.seed,
        args.t_max,
        args.max_objects,
        args.threads,
        filter_cfg,
        perturb_cfg,
        args.scene_score,
    )
    rounds = " in scene rounds" if r.get("scene_rounds") else ""
    return (
        f"bench refine3d [{r['backend']}{rounds}]: DirAcc {r['DirAcc']:.1f}  FullAcc {r['FullAcc']:.1f}  "
        f"DepthErr {r['DepthErr']:.3f}  n {r['n']} ({r['accounting']['objects']} objects, "
        f"{r['accounting']['samples_rejected']} samples rejected) -> {args.out}"
    )


# ---------------------------------------------------------------- the evaluate stage's experiment


def make_backends(cfg, optional: Sequence[str] = ()) -> tuple[list[tuple[str, object, str]], list[str]]:
    """(spec, decider, table row name) of cfg.backends; skipped (returned, each with its reason in
    brackets): an optional spec whose model is missing, and a spec that decides exactly as an earlier one
    (same decider name, same model: e.g. `vlm:FOLDER` of a model trained without the CoT, which is served
    without one). A decider whose name repeats with ANOTHER model (models/decision_coupled.onnx is a
    decision-cnn-onnx too) gets its row named `<name>:<model stem>`."""
    from ..refine.backends import make_decider, spec_model_path

    deciders, skipped, seen = [], [], {}
    for spec in cfg.backends:
        if spec in optional and not spec_model_path(spec).exists():
            skipped.append(f"{spec} (optional, absent)")
            continue
        dec = make_decider(spec, threads=cfg.threads, seed=cfg.seed)
        model = spec_model_path(spec)
        if dec.name in seen and seen[dec.name][1] == model:
            skipped.append(f"{spec} (decides as {seen[dec.name][0]}, scored above)")
            continue
        row = dec.name if dec.name not in seen else f"{dec.name}:{model.name.split('.')[0]}"
        seen.setdefault(dec.name, (spec, model))
        deciders.append((spec, dec, row))
    return deciders, skipped


def object_subset(ts: TestSet, max_objects: int, seed: int) -> TestSet:
    """The samples of at most max_objects of the split's objects (seeded; every slot of each), so a
    slow backend (the VLM on CPU) is scored on a stratified subset; the full set when 0 or smaller."""
    if not max_objects or len(ts.objects) <= max_objects:
        return ts
    keep = set(np.random.default_rng(seed).choice(len(ts.objects), max_objects, replace=False).tolist())
    return TestSet(
        ts.objects, [s for s in ts.samples if s.obj in keep], {**ts.accounting, "scored_objects": len(keep)}, ts.rejects
    )


def evaluate_refine3d(
    cfg,
    filter_cfg: FilterConfig,
    perturb_cfg: PerturbConfig,
    metrics_dir: str | Path = "metrics",
    plots_dir: str | Path = "plots",
    progress: bool = True,
    name: str = "refine3d",
) -> dict:
    """Every backend on every split -> metrics/<name>.json ({backend: {split: headline}}),
    metrics/<name>_confusion.json (matrices, per-slot accuracy, accounting) and one confusion
    PNG per backend in plots_dir (confusion_<backend>.png). name: refine3d, or refine3d_cot for
    the stage that scores refine3d.cot_backends."""
    table: dict[str, dict] = {}
    detail: dict[str, dict] = {}
    accounting, skipped = {}, []
    for split, entries in cfg.splits.items():
        ts = build_test_set(entries, filter_cfg, perturb_cfg, cfg.seed, cfg.max_objects)
        accounting[split] = ts.accounting
        if not ts.samples:
            raise DataError(
                ", ".join(e["dataset"] for e in entries), None, f"split {split}: no test samples {ts.accounting}"
            )
        deciders, skipped = make_backends(cfg, cfg.optional)  # fresh per split: the random backend restarts its seed
        for spec, dec, row in deciders:
            cap = cfg.backend_max_objects.get(spec, 0)
            m = score_backend(
                object_subset(ts, cap, cfg.seed),
                dec,
                cfg.t_max,
                progress=progress,
                scene_score=cfg.scene_score,
                seed=cfg.seed,
            )
            table.setdefault(row, {})[split] = headline(m)
            detail.setdefault(row, {})[split] = {
                k: v for k, v in m.items() if k not in ("DirAcc", "FullAcc", "DepthErr", "per_class")
            }
            detail[row][split].update(spec=spec, max_objects=cap or None)
            if progress:
                print(
                    f"refine3d {split:>15} {row:>24}: DirAcc {m['DirAcc']:5.1f}  FullAcc {m['FullAcc']:5.1f}  "
                    f"DepthErr {m['DepthErr']:.3f}  n {m['n']}"
                )
        del ts
    metrics_dir, plots_dir = Path(metrics_dir), Path(plots_dir)
    atomic_write_json(metrics_dir / f"{name}.json", table, indent=2)
    atomic_write_json(
        metrics_dir / f"{name}_confusion.json",
        {
            "note": BACKEND_NOTES,
            "action_labels": ACTION_LABELS,
            "direction_labels": ["closer", "ok", "farther"],
            "rows": "target",
            "columns": "predicted",
            "seed": cfg.seed,
            "t_max": cfg.t_max,
            "accounting": accounting,
            "skipped_backends": skipped,
            "backends": detail,
        },
        indent=2,
    )
    for name, per_split in detail.items():
        plot_confusion(name, per_split, plots_dir / f"confusion_{name}.png")
    return table


BACKEND_NOTES = {
    "decision-cnn-onnx": "small CNN decision model under onnxruntime: the paper's lightweight discriminative action "
    "classifier, the CPU STAND-IN for the VLM",
    "decision-cnn-onnx-int8": "the same CNN stand-in, int8 dynamically quantised",
    "decision-cnn-torch": "the same CNN stand-in under torch (checkpoint)",
    "geometric-fit": "geometric projection fitting (paper App. A.1): 1-D search on the ray for the max 2D IoU "
    "between the projected cuboid envelope and the tight 2D box (GT here: an oracle input)",
    "always-ok": "trivial baseline: never moves a box",
    "random": "trivial baseline: uniform direction, then uniform magnitude (seeded)",
    "vlm-tiny": "the RefineAny3D VLM path on a TINY RANDOM-INIT Qwen3-VL trained on CPU (not the paper's model; "
    "its accuracy says nothing about the paper's), scored on refine3d.backend_max_objects objects per split",
    "vlm": "the RefineAny3D VLM (a Qwen3-VL checkpoint), constrained decoding",
    "scene-fusion": "non-visual: the box's depth fused with the ground plane fitted from the image's other boxes "
    "(scored in scene rounds: every object of an image perturbed at once, refine3d.scene_score as their score)",
    "scene-regressor": "non-visual: a linear correction from scene features (scene rounds, as scene-fusion)",
    "gain-head": "non-visual: an MLP predicting each action's IoU gain from scene features (scene rounds, as "
    "scene-fusion)",
    "gain-head-plans": "non-visual: the gain head that also scores scene plans (the fusion's depth, either ground "
    "opinion) and may move a box to one (scene rounds, as scene-fusion)",
}


def plot_confusion(name: str, per_split: dict, path: Path) -> Path:
    """A row-normalised 7x7 action confusion heatmap per split, counts written in the cells."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io.atomic import atomic_write_bytes

    splits = list(per_split)
    fig, axes = plt.subplots(1, len(splits), figsize=(4.2 * len(splits), 4.8), squeeze=False)
    for ax, split in zip(axes[0], splits):
        conf = np.asarray(per_split[split]["confusion_action"], dtype=np.float64)  # (7, 7)
        norm = conf / np.maximum(conf.sum(axis=1, keepdims=True), 1)
        ax.imshow(norm, vmin=0, vmax=1, cmap="Blues")
        for (i, j), v in np.ndenumerate(conf):
            ax.text(j, i, int(v), ha="center", va="center", fontsize=7, color="white" if norm[i, j] > 0.5 else "black")
        ax.set_xticks(range(7), ACTION_LABELS, rotation=60, fontsize=7)
        ax.set_yticks(range(7), ACTION_LABELS, fontsize=7)
        ax.set_title(f"{split} (n={per_split[split]['n']})", fontsize=9)
        ax.set_xlabel("predicted", fontsize=8)
        ax.set_ylabel("target", fontsize=8)
    fig.suptitle(f"Refine3D first-step actions: {name}", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


__all__ = [
    "ACTION_LABELS",
    "TestSet",
    "add_bench",
    "build_test_set",
    "depth_error",
    "first_step_metrics",
    "evaluate_refine3d",
    "run_refine3d",
    "score_backend",
]
