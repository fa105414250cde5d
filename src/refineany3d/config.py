"""Pipeline configuration as grouped dataclasses; params.yaml is their serialised form.

Each section of params.yaml maps to one dataclass below, validated in __post_init__. An
unknown key is an error (a typo must not silently fall back to a default). Load with
`Params.from_yaml("params.yaml")`; tests check every `params:` key in dvc.yaml exists here.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from .io.kitti import CAM_OFFSETS


@dataclass
class KittiConfig:
    """Real KITTI-layout folders converted to Omni3D JSON (stage `convert_kitti`)."""

    roots: dict[str, str] = field(default_factory=dict)
    """name -> KITTI root (ROOT/<split>/{image_2,label_2,calib}); relative to the repo or absolute."""
    results: dict[str, str] = field(default_factory=dict)
    """name -> a KITTI result folder (NNNNNN.txt with scores) drawn as predictions on that root."""
    split: str = "training"
    """Sub-folder of each root that holds image_2 / label_2 / calib."""
    cam_offset: str = "p2"
    """Camera-2 offset added to KITTI locations: p2 = K^-1 P2[:, 3], none = 0 (docs/coordinates.md)."""
    partitions: dict[str, dict[str, list[str]]] = field(default_factory=dict)
    """name -> {part: [first frame, last frame]} (inclusive, by frame id): a FIXED split of a root's
    frames, written beside the whole root as data/kitti/<name>_<part>.json (kitti_tiny101: frames
    000000-000034 train, 000035-000049 test). Parts may not overlap."""

    def __post_init__(self) -> None:
        for name, parts in self.partitions.items():
            if name not in self.roots:
                raise ValueError(f"kitti.partitions names {name!r}, which is not in kitti.roots")
            spans = sorted(
                (str(r[0]), str(r[1]), part) for part, r in parts.items() if isinstance(r, list | tuple) and len(r) == 2
            )
            if len(spans) != len(parts) or any(a > b for a, b, _ in spans):
                raise ValueError(f"kitti.partitions.{name}: each part is [first, last] frame ids with first <= last")
            if any(spans[i][1] >= spans[i + 1][0] for i in range(len(spans) - 1)):
                raise ValueError(f"kitti.partitions.{name}: parts overlap: {parts}")
        if self.cam_offset not in CAM_OFFSETS:
            raise ValueError(f"kitti.cam_offset must be one of {CAM_OFFSETS}, got {self.cam_offset!r}")
        if not self.split:
            raise ValueError("kitti.split must not be empty")
        unknown = set(self.results) - set(self.roots)
        if unknown:
            raise ValueError(f"kitti.results names {sorted(unknown)} that are not in kitti.roots")


@dataclass
class DataConfig:
    """The embedded synthetic Omni3D-format dataset (stage `data`, `refineany3d synth`; docs/synthetic.md)."""

    preset: str = "demo"
    """Image size and split plan (refineany3d.synth.presets): tiny (CI), demo (640x480), full."""
    images: int = 900
    """Scenes per sub-dataset (SynthStreet, SynthRoom, SynthTabletop), split 70/10/20 into train/val/test."""
    seed: int = 0
    """Seed of every scene; the same seed gives byte-identical images and JSON."""
    workers: int = 2
    """Render processes; the output does not depend on it."""

    def __post_init__(self) -> None:
        from .synth.presets import PRESETS

        if self.preset not in PRESETS:
            raise ValueError(f"data.preset must be one of {sorted(PRESETS)}, got {self.preset!r}")
        if self.images < 0 or self.seed < 0 or self.workers < 1:
            raise ValueError(
                f"data.images and data.seed must be >= 0 and data.workers >= 1, got "
                f"{self.images}, {self.seed}, {self.workers}"
            )


@dataclass
class VizConfig:
    """Wireframe pictures (stage `viz_kitti`)."""

    min_score: float = 0.0
    """Predictions below this score are not drawn."""
    max_images: int = 0
    """Draw at most this many images per dataset (0 = all)."""

    def __post_init__(self) -> None:
        if self.max_images < 0:
            raise ValueError(f"viz.max_images must be >= 0, got {self.max_images}")


@dataclass
class FilterConfig:
    """Geometric + metadata annotation filter (stage `filter`; paper App. "Annotation Filtering").

    Defaults are the paper's thresholds. Rules run in a fixed order and a rejected annotation
    records its first failing rule (refineany3d.curation.filter).
    """

    inputs: list[str] = field(
        default_factory=lambda: ["data/omni3d/Omni3D/*_train.json", "data/omni3d/Omni3D/*_val.json"]
    )
    """Glob patterns of Omni3D dataset JSONs (relative to the repo or absolute), read in sorted order."""
    image_root: str = "data/omni3d"
    """Folder every image `file_path` is relative to; each image file must exist under it."""
    min_footprint_px: float = 32.0
    """The 2D footprint (bbox2D_tight, else bbox2D_trunc, else bbox2D_proj) must be at least this wide and high."""
    max_truncation: float = 0.05
    """Keep `truncation` <= this (a negative value = unknown; see unknown_passes)."""
    min_visibility: float = 0.8
    """Keep `visibility` >= this (a negative value = unknown; see unknown_passes)."""
    min_visibility_nuscenes: float = 0.6
    """The visibility threshold for nuScenes, whose visibility is binned coarsely."""
    nuscenes_names: list[str] = field(default_factory=lambda: ["nuscenes"])
    """A dataset is nuScenes when its info.name contains one of these (case-insensitive)."""
    min_iou_tight_proj: float = 0.85
    """When bbox2D_tight and bbox2D_proj are both set, keep IoU(tight, proj) > this."""
    max_geom_truncation: float = 0.05
    """Keep 1 - area(bbox2D_trunc) / area(bbox2D_proj) <= this (when bbox2D_proj is set)."""
    unknown_passes: bool = True
    """Omni3D's convention: truncation / visibility < 0 means unknown and passes its rule."""

    def __post_init__(self) -> None:
        if not self.inputs or not all(isinstance(p, str) and p for p in self.inputs):
            raise ValueError(f"filter.inputs must be a non-empty list of glob strings, got {self.inputs!r}")
        if not self.image_root:
            raise ValueError("filter.image_root must not be empty")
        if self.min_footprint_px < 0:
            raise ValueError(f"filter.min_footprint_px must be >= 0, got {self.min_footprint_px}")
        for name in (
            "max_truncation",
            "min_visibility",
            "min_visibility_nuscenes",
            "min_iou_tight_proj",
            "max_geom_truncation",
        ):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"filter.{name} must be in [0, 1], got {value}")


@dataclass
class PerturbConfig:
    """Depth-perturbation training set (stage `perturb`; paper App. "Depth-Perturbation Training Set")."""

    seed: int = 0
    """Each annotation's RNG is seeded from (seed, ann_id): results do not depend on sharding."""
    crop_size: int = 336
    """Side of the square crop (pixels)."""
    crop_margin: float = 1.5
    """Crop side = margin x the longer side of bbox2D_tight (else bbox2D_proj)."""
    jpeg_quality: int = 95
    """JPEG quality of the stored crops (and of rendered samples when render_samples)."""
    min_wireframe_px: float = 8.0
    """A perturbed wireframe whose larger crop-pixel extent is below this is degenerate: re-sample."""
    max_attempts: int = 20
    """Draws per slot before the sample becomes a reject (behind the camera / degenerate)."""
    shard_size: int = 256
    """Annotations per shard (in ann_id order); a shard is the unit of fan-out and of resume."""
    workers: int = 1
    """Processes the DVC stage uses for shards (the Prefect flow fans out on its task runner instead)."""
    render_samples: bool = False
    """Also store each sample's rendered picture (crop + wireframe) as JPEG; consumers can always
    re-render from the crop with refineany3d.render.render_sample."""
    contact_sheet_objects: int = 4
    """Objects (rows of 9 samples) in plots/perturb_examples.png."""

    @property
    def crop(self):
        """The crop spec (refineany3d.render.CropSpec) of these samples: what a model trained on them sees."""
        from .render import CropSpec

        return CropSpec(self.crop_size, self.crop_margin)

    def __post_init__(self) -> None:
        if self.crop_size < 16:
            raise ValueError(f"perturb.crop_size must be >= 16, got {self.crop_size}")
        if self.crop_margin < 1.0:
            raise ValueError(f"perturb.crop_margin must be >= 1, got {self.crop_margin}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"perturb.jpeg_quality must be in [1, 100], got {self.jpeg_quality}")
        if self.min_wireframe_px < 0:
            raise ValueError(f"perturb.min_wireframe_px must be >= 0, got {self.min_wireframe_px}")
        for name in ("max_attempts", "shard_size", "workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"perturb.{name} must be >= 1, got {getattr(self, name)}")
        if self.contact_sheet_objects < 0:
            raise ValueError(f"perturb.contact_sheet_objects must be >= 0, got {self.contact_sheet_objects}")


@dataclass
class SemanticFilterConfig:
    """VLM-based semantic filter (stage `semantic_filter`; paper App. "VLM-based semantic filter").

    backend "heuristic" is the offline STAND-IN (HeuristicJudge, recorded as "heuristic-standin");
    "openai" asks an OpenAI-compatible server (vLLM / SGLang serving Qwen3-VL-30B-A3B-Instruct, the
    paper's judge); "transformers" runs a local checkpoint folder.
    """

    backend: str = "heuristic"
    """heuristic (offline stand-in) | openai (OpenAI-compatible chat-completions server) | transformers (local)."""
    base_url: str = "http://127.0.0.1:8000/v1"
    """openai: the server's API root (the part before /chat/completions)."""
    model: str = "Qwen/Qwen3-VL-30B-A3B-Instruct"
    """openai: the served model name."""
    api_key_env: str = "REFINEANY3D_API_KEY"
    """openai: environment variable holding the API key (OPENAI_API_KEY is the fallback); the key is
    sent as a Bearer header and never logged or written."""
    structured_output: str = "json_schema"
    """openai: json_schema (response_format, vLLM/SGLang) | vllm_structured_outputs (vLLM >= 0.12) |
    guided_json (vLLM < 0.12) | none. Answers are validated against the schema regardless."""
    checkpoint: str = ""
    """transformers: the local checkpoint folder (config.json, weights, processor files)."""
    device: str = "auto"
    """transformers: auto (cuda when available) | cpu | cuda | cuda:N."""
    dtype: str = "auto"
    """transformers: auto | bfloat16 | float16 | float32."""
    concurrency: int = 8
    """openai: requests in flight (thread pool); transformers: crops per generate batch."""
    timeout_s: float = 120.0
    """openai: per-request timeout (seconds)."""
    max_retries: int = 4
    """openai: retries of a request after a transport failure (timeout, connection error, 429/5xx),
    with exponential backoff from backoff_s; then the stage fails and a rerun asks only what is missing."""
    backoff_s: float = 1.0
    """openai: first retry delay; doubles per retry (jittered, capped at 60 s)."""
    malformed_retries: int = 2
    """Answers that do not validate are asked again this many times, then the record is a reject."""
    max_tokens: int = 300
    """Generation budget of one answer."""
    temperature: float = 0.0
    """openai: sampling temperature (0 = greedy)."""
    cache_dir: str = "data/cache/semantic_filter"
    """Where answers are cached (responses.jsonl, keyed by ann_id, backend, model, prompt hash, crop
    hash). Not a DVC output: it survives reruns so nothing is asked twice. The heuristic is not cached."""
    chunk_size: int = 64
    """Crops built and judged per chunk (bounds memory; answers are cached per chunk)."""
    examples: int = 8
    """Crops on the contact sheet plots/semantic_examples.png (half kept, half rejected when possible)."""

    def __post_init__(self) -> None:
        if self.backend not in ("heuristic", "openai", "transformers"):
            raise ValueError(f"semantic_filter.backend must be heuristic, openai or transformers, got {self.backend!r}")
        modes = ("json_schema", "vllm_structured_outputs", "guided_json", "none")
        if self.structured_output not in modes:
            raise ValueError(
                f"semantic_filter.structured_output must be one of {modes}, got {self.structured_output!r}"
            )
        if self.backend == "transformers" and not self.checkpoint:
            raise ValueError("semantic_filter.checkpoint must be set when backend is transformers")
        for name in ("concurrency", "chunk_size", "max_tokens"):
            if getattr(self, name) < 1:
                raise ValueError(f"semantic_filter.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("max_retries", "malformed_retries", "examples"):
            if getattr(self, name) < 0:
                raise ValueError(f"semantic_filter.{name} must be >= 0, got {getattr(self, name)}")
        if self.timeout_s <= 0 or self.backoff_s < 0 or self.temperature < 0:
            raise ValueError("semantic_filter: timeout_s must be > 0, backoff_s and temperature >= 0")
        if not self.api_key_env or not self.cache_dir:
            raise ValueError("semantic_filter.api_key_env and semantic_filter.cache_dir must not be empty")


@dataclass
class DecisionAugmentConfig:
    """Training-time augmentations of the decision model (refineany3d.decision.data)."""

    resample_r: bool = True
    """Draw a fresh r uniformly in the sample's slot each time it is rendered (same target action; the
    stored draw is kept when the new box is behind the camera or degenerate)."""
    hflip: bool = True
    """Mirror the rendered sample left-right (image and wireframe together: the depth error is unchanged)."""
    color_jitter: float = 0.2
    """Brightness / contrast / saturation jitter amplitude (0 = off), applied to the rendered picture."""
    crop_jitter: float = 0.0
    """Re-crop the fixed crop by up to this fraction (zoom and shift) before the wireframe is drawn, so
    the model leans less on the exact crop frame of the GT 2D box (inference crops come from a
    detector's 2D box). Off by default: on the Refine3D crops (exact GT boxes) 0.04 cost about 9
    DirAcc points in a measured dev run."""
    blur_prob: float = 0.2
    """Probability of a down-and-up resample (a low-resolution object) of the crop."""
    noise_sd: float = 0.0
    """Sensor noise (sim-to-real): Gaussian pixel noise of sd U(0, noise_sd) x 255 added to the crop
    before the wireframe is drawn (the wireframe stays clean, as at inference). 0 = off."""
    jpeg_prob: float = 0.0
    """Probability of a JPEG round trip of the crop at quality U(20, 80) before the wireframe is drawn
    (the compression artefacts of real photos). 0 = off."""

    def __post_init__(self) -> None:
        for name in ("color_jitter", "crop_jitter", "blur_prob", "noise_sd", "jpeg_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"decision.augment.{name} must be in [0, 1], got {getattr(self, name)}")


@dataclass
class DecisionConfig:
    """The small CNN decision model (stage `train_decision`): the paper's lightweight discriminative
    action classifier and the CPU stand-in for the VLM, trained on the same perturbation samples
    with the same direction / magnitude targets (refineany3d.decision)."""

    input_size: int = 128
    """Side (px) the 336x336 rendered sample is downscaled to (INTER_AREA) before the CNN; the VLM sees 336."""
    width: list[int] = field(default_factory=lambda: [32, 48, 96])
    """Channels of the stem and of each following stride-2 stage (the final map is input_size / 16 square)."""
    patch: int = 4
    """Stem: 4 = a 4x4 stride-4 patchify conv (cheap to train on a CPU), 2 = a 3x3 stride-2 conv."""
    coords: bool = True
    """Two constant coordinate input channels (x, y in [-1, 1], CoordConv)."""
    global_pool: bool = True
    """Feed the global max and mean of the last conv map to the hidden layer besides the flattened map."""
    context: bool = False
    """Camera-aware inputs (issue 12, item 5; refineany3d.decision.context): f-normalised ray-direction
    channels from K and the crop transform, plus the crop's angular size and log(d / s_obj) as numbers.
    False = the paper's image-only classifier (models/decision.onnx); stage train_camaware sets it."""
    hidden: int = 128
    """Width of the shared fully connected layer before the two heads."""
    epochs: int = 5
    """Passes over the training samples."""
    lr: float = 1e-3
    """Peak AdamW learning rate (linear warm-up over the first 5% of steps, then cosine to 0)."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    batch_size: int = 64
    """Samples per optimiser step."""
    label_smoothing: float = 0.05
    """Label smoothing of both cross-entropy losses."""
    magnitude_weight: float = 1.0
    """Weight of the magnitude loss (computed on non-ok targets only) against the direction loss."""
    ratio_weight: float = 1.0
    """Weight of the auxiliary smooth-L1 regression of the shift ratio r (a training-only head; 0 = off)."""
    calibrate: bool = True
    """After training, fit additive logit biases of both heads on the validation split (grid search) and
    fold them into the heads: corrects a systematic lean toward one direction / magnitude."""
    seed: int = 0
    """Seeds the weights, the sample order, the augmentations and the validation split."""
    val_fraction: float = 0.1
    """Share of annotations (all 9 slots of an object go to the same side) held out for validation."""
    splits: list[str] = field(default_factory=lambda: ["train"])
    """Dataset splits (samples.parquet `split`) the model trains and validates on (validation = a held-out
    share of annotations). Not `val` by default: the synthetic val files contain the novel categories."""
    max_samples: int = 0
    """Use at most this many training samples (a seeded subset; 0 = all)."""
    threads: int = 2
    """torch intra-op threads."""
    workers: int = 1
    """DataLoader worker processes that decode and render samples (0 = in the training process)."""
    augment: DecisionAugmentConfig = field(default_factory=DecisionAugmentConfig)
    """Training-time augmentations (validation samples are never augmented)."""

    def __post_init__(self) -> None:
        if not 32 <= self.input_size <= 336 or self.input_size % 16:
            raise ValueError(f"decision.input_size must be a multiple of 16 in [32, 336], got {self.input_size}")
        if self.patch not in (2, 4):
            raise ValueError(f"decision.patch must be 2 or 4, got {self.patch}")
        if len(self.width) != {4: 3, 2: 4}[self.patch] or min(self.width) < 1:
            raise ValueError(
                f"decision.width must be {({4: 3, 2: 4})[self.patch]} positive channel counts for patch "
                f"{self.patch} (a final map of input_size / 16), got {self.width}"
            )
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"decision.val_fraction must be in (0, 1), got {self.val_fraction}")
        for name in ("hidden", "epochs", "batch_size", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"decision.{name} must be >= 1, got {getattr(self, name)}")
        if (
            self.lr <= 0
            or self.weight_decay < 0
            or not 0 <= self.label_smoothing < 1
            or min(self.magnitude_weight, self.ratio_weight) < 0
        ):
            raise ValueError(
                "decision.lr must be > 0, weight_decay >= 0, label_smoothing in [0, 1), magnitude/ratio_weight >= 0"
            )
        if self.max_samples < 0 or self.workers < 0:
            raise ValueError("decision.max_samples and decision.workers must be >= 0")
        if not self.splits:
            raise ValueError("decision.splits must name at least one split")


@dataclass
class ExportConfig:
    """ONNX export of the decision model (stage `export`; refineany3d.decision.export)."""

    opset: int = 18
    """ONNX opset of the exported graph."""
    parity_atol: float = 1e-4
    """The stage fails when the max |logit(torch) - logit(onnxruntime)| over the parity samples exceeds this."""
    parity_samples: int = 64
    """Validation samples (rendered) the parity check runs on, in batches of two sizes (dynamic batch axis)."""
    int8: bool = True
    """Also write an int8 dynamically quantised copy (onnxruntime.quantization) and report its accuracy change."""
    eval_samples: int = 900
    """Validation samples on which float and int8 ONNX accuracy are compared (0 = all)."""
    threads: int = 2
    """onnxruntime intra-op threads."""

    def __post_init__(self) -> None:
        if not 13 <= self.opset <= 23:
            raise ValueError(f"export.opset must be in [13, 23], got {self.opset}")
        if not self.parity_atol > 0:
            raise ValueError(f"export.parity_atol must be > 0, got {self.parity_atol}")
        if self.parity_samples < 2 or self.eval_samples < 0 or self.threads < 1:
            raise ValueError("export.parity_samples must be >= 2, eval_samples >= 0, threads >= 1")


@dataclass
class RefineConfig:
    """The `refine` stage (refineany3d.refine.files): the iterative loop over the detector's test
    predictions, the auto-labels (with autolabel.refine_backend) and the LiDAR boxes on real KITTI
    frames (a do-no-harm check). `refineany3d refine` takes the same backends by --model."""

    model: str = "gainhead:models/gain_head/seed0.json"
    """Backend of the detector's predictions: a model path (.onnx, .pt, a folder with decision.pt), a
    scene backend (gainhead:, fusion:, regressor:) or a name (geometric, always-ok, random; see
    refineany3d.refine.backends.make_decider). Default: the closed-set refiner with the best val AP3D."""
    kitti_backends: list[str] = field(
        default_factory=lambda: [
            "gainhead:models/gain_head/seed0.json",
            "models/decision.onnx",
            "models/decision_cam.onnx",
        ]
    )
    """Backends run on the real KITTI LiDAR boxes (kitti.results): the share of first-call <depth_ok>
    answers is the do-no-harm check (those boxes are already accurate)."""
    t_max: int = 2
    """Safeguard cap on decide calls per object (the paper's T_max)."""
    threads: int = 2
    """Intra-op threads of the onnx / torch backends."""
    chunk: int = 256
    """Objects refined together (one batched decide per step); bounds the memory of crops."""

    def __post_init__(self) -> None:
        if self.t_max < 1 or self.threads < 1 or self.chunk < 1:
            raise ValueError("refine.t_max, refine.threads and refine.chunk must be >= 1")
        if not self.model or not all(self.kitti_backends):
            raise ValueError("refine.model and every refine.kitti_backends entry must not be empty")


ENTRY_KEYS = {"dataset", "image_root", "exclude_categories"}


@dataclass
class Refine3DConfig:
    """The Refine3D benchmark (paper §5.1, App. "Refine3D Benchmark Details"; refineany3d.experiments.refine3d),
    run by the `evaluate` stage for every backend on every split."""

    splits: dict[str, list[dict]] = field(default_factory=dict)
    """split name -> list of {dataset: Omni3D JSON, image_root: folder[, exclude_categories: [names]]} whose
    GT boxes are perturbed; the word "novel" in exclude_categories = the file's own novel categories."""
    backends: list[str] = field(
        default_factory=lambda: [
            "models/decision.onnx",
            "models/decision.int8.onnx",
            "models/decision",
            "models/decision_cam.onnx",
            "geometric",
            "always-ok",
            "random",
        ]
    )
    """Backend specs (refineany3d.refine.backends.make_decider), in table order."""
    cot_backends: list[str] = field(default_factory=list)
    """Backends scored by their own stage, evaluate_refine3d_cot, into metrics/refine3d_cot.json (same splits,
    seed and table): the tiny VLM's CoT twin (stages train_stage2_cot, export_vlm_cot), kept out of
    evaluate_refine3d so that `make demo`, which targets that stage, does not train it."""
    optional: list[str] = field(default_factory=lambda: ["models/decision.int8.onnx"])
    """Specs of backends that may be absent (e.g. the int8 model when export.int8 is off): skipped and reported."""
    backend_max_objects: dict[str, int] = field(default_factory=dict)
    """spec -> score that backend on at most this many objects per split (a seeded subset, all 9 slots of
    each; 0 = all): for slow backends such as the VLM on CPU. The cap is recorded per split in
    metrics/refine3d_confusion.json and n in metrics/refine3d.json says how many samples were scored."""
    seed: int = 0
    """Seeds the perturbation ratios (per annotation) and the random backend."""
    t_max: int = 2
    """Refinement loop cap for DepthErr."""
    max_objects: int = 0
    """Use at most this many annotations per split (a seeded subset; 0 = all); each gives 9 samples."""
    threads: int = 2
    """Intra-op threads of the onnx / torch backends."""
    scene_score: float = 0.5
    """Detector score given to every perturbed box when a scene-aware, non-visual backend (scene fusion,
    the regressor, the gain head) is scored in scene rounds (experiments.refine3d): Refine3D has no
    detector; 0.5 is a mid-confidence detection, fixed before any score was seen."""

    def __post_init__(self) -> None:
        if not 0.0 < self.scene_score < 1.0:
            raise ValueError(f"refine3d.scene_score must lie in (0, 1), got {self.scene_score}")
        for name, entries in self.splits.items():
            if (
                not isinstance(entries, list)
                or not entries
                or not all(isinstance(e, dict) and {"dataset", "image_root"} <= set(e) <= ENTRY_KEYS for e in entries)
            ):
                raise ValueError(
                    f"refine3d.splits.{name} must be a non-empty list of " "{dataset, image_root[, exclude_categories]}"
                )
        if not self.backends:
            raise ValueError("refine3d.backends must not be empty")
        if self.t_max < 1 or self.threads < 1 or self.max_objects < 0:
            raise ValueError("refine3d.t_max and refine3d.threads must be >= 1, max_objects >= 0")
        known = set(self.backends) | set(self.cot_backends)
        bad = {k: v for k, v in self.backend_max_objects.items() if k not in known or int(v) < 0}
        if bad:
            raise ValueError(f"refine3d.backend_max_objects: {bad} (keys must be refine3d.backends specs, values >= 0)")


@dataclass
class TinyVLMConfig:
    """Sizes of the tiny random Qwen3-VL built when `vlm.model` is "tiny" (refineany3d.vlm.builder).

    ~1.3 M parameters: a CPU stand-in for Qwen3-VL-8B that runs the real code path (deepstack,
    M-RoPE, processor, chat template, KV-cache generation). Its results are labelled "tiny
    random-init Qwen3-VL trained on CPU — not the paper's model" everywhere."""

    vocab_size: int = 2000
    """BPE vocabulary target of the locally trained tokenizer (7 Qwen specials included); the merges stop
    earlier when the corpus runs out of pairs."""
    reserved_rows: int = 64
    """Embedding rows beyond the tokenizer's ids, like the real checkpoint's padded vocabulary (151936 rows
    for ~151.7 k ids): the action tokens land in these rows without a resize."""
    pad_vocab_to: int = 64
    """Embedding rows (ids + reserved_rows) are rounded up to a multiple of this."""
    hidden_size: int = 128
    """LLM hidden size (= the vision merger's output size)."""
    intermediate_size: int = 256
    """LLM MLP width."""
    num_layers: int = 2
    """LLM decoder layers."""
    num_heads: int = 4
    """LLM attention heads (head_dim = hidden_size / num_heads)."""
    num_kv_heads: int = 2
    """LLM key/value heads (GQA)."""
    vision_depth: int = 2
    """Vision transformer blocks."""
    vision_hidden_size: int = 64
    """Vision hidden size."""
    vision_intermediate_size: int = 128
    """Vision MLP width."""
    vision_num_heads: int = 4
    """Vision attention heads."""
    tie_embeddings: bool = False
    """Tie lm_head to embed_tokens (Qwen3-VL-8B is untied)."""

    def __post_init__(self) -> None:
        if self.reserved_rows < 0:
            raise ValueError(f"vlm.tiny.reserved_rows must be >= 0, got {self.reserved_rows}")
        for name in (
            "vocab_size",
            "pad_vocab_to",
            "hidden_size",
            "intermediate_size",
            "num_layers",
            "num_heads",
            "num_kv_heads",
            "vision_depth",
            "vision_hidden_size",
            "vision_intermediate_size",
            "vision_num_heads",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"vlm.tiny.{name} must be >= 1, got {getattr(self, name)}")
        if self.vocab_size < 300:
            raise ValueError(f"vlm.tiny.vocab_size must be >= 300 (256 bytes + specials), got {self.vocab_size}")
        if self.hidden_size % self.num_heads or (self.hidden_size // self.num_heads) % 2:
            raise ValueError("vlm.tiny.hidden_size / num_heads must be an even integer head_dim")
        if self.num_heads % self.num_kv_heads or self.vision_hidden_size % self.vision_num_heads:
            raise ValueError(
                "vlm.tiny: num_heads must be a multiple of num_kv_heads, vision heads must divide its hidden size"
            )


@dataclass
class VLMStage1Config:
    """Stage 1, action-token warm-up (stage `train_stage1`; paper App. "Two-Stage Training Protocol"):
    only the new token rows of embed_tokens and lm_head train."""

    lr: float = 5e-3
    """AdamW peak learning rate."""
    warmup: float = 0.05
    """Warm-up fraction of the optimiser steps (then cosine decay to 0)."""
    epochs: float = 1.0
    """Passes over the (subsampled) training set."""
    subsample: float = 0.1
    """Fraction of the training samples used, stratified by target action (1.0 = all)."""
    weight_decay: float = 0.0
    """AdamW decay of the trainable row deltas only (pulls them toward their initialisation; frozen rows never
    decay)."""
    grad_clip: float = 0.0
    """Max gradient norm (0 = no clipping)."""
    max_steps: int = 0
    """Stop after this many optimiser steps (0 = the epochs decide)."""
    skip: bool = False
    """The "No Stage 1" ablation: stage 1 only adds the token rows (initialised as token_init says)."""

    def __post_init__(self) -> None:
        check_stage(self, "vlm.stage1")


@dataclass
class VLMStage2Config:
    """Stage 2, joint fine-tuning (stage `train_stage2`): LLM + token rows train, vision tower frozen."""

    lr: float = 1e-5
    """AdamW peak learning rate."""
    warmup: float = 0.03
    """Warm-up fraction of the optimiser steps (then cosine decay to 0)."""
    epochs: float = 1.0
    """Passes over the (subsampled) training set."""
    subsample: float = 1.0
    """Fraction of the training samples used, stratified by target action (the paper's data-scale ablation)."""
    weight_decay: float = 0.0
    """AdamW decoupled weight decay of the trainable tensors."""
    grad_clip: float = 1.0
    """Max gradient norm (0 = no clipping)."""
    unfreeze_vision: bool = False
    """Ablation "No freeze vision": the vision tower (patch embed, blocks, mergers) trains too."""
    max_steps: int = 0
    """Stop after this many optimiser steps (0 = the epochs decide)."""
    cot_share: float = 1.0
    """With use_cot: the share of training samples answered with their CoT (a fixed draw per sample); the
    others answer with the bare Action line, the no-CoT answer. 1 = every sample (the paper)."""

    def __post_init__(self) -> None:
        check_stage(self, "vlm.stage2")
        if not 0.0 <= self.cot_share <= 1.0:
            raise ValueError(f"vlm.stage2.cot_share must be in [0, 1], got {self.cot_share}")


def scratch_stage1() -> VLMStage1Config:
    return VLMStage1Config(lr=5e-3, warmup=0.05, epochs=1.0, subsample=0.1, max_steps=20)


def scratch_stage2() -> VLMStage2Config:
    return VLMStage2Config(lr=1e-4, warmup=0.05, epochs=2.0, grad_clip=1.0, unfreeze_vision=True, cot_share=0.0)


@dataclass
class VLMRecipeConfig:
    """The from-scratch recipe (issue 14; docs/scaling.md, "can it see"): what a randomly initialised
    few-million-parameter Qwen3-VL needs on 2 CPU cores, where the paper's recipe (lr 1e-5, vision frozen,
    320 px; made for a pretrained 8B) leaves it at chance. Used in place of `vlm.stage1` / `vlm.stage2` /
    `vlm.max_pixels` when `vlm.recipe` resolves to from_scratch (auto: whenever `vlm.model` is "tiny")."""

    max_pixels: int = 16384
    """Pixel budget per image: 128 x 128 (16 merged visual tokens), enough for the wireframe-vs-object size
    rule the "can it see" test learns, and 6x fewer visual tokens than the paper's 320 px."""
    stage1: VLMStage1Config = field(default_factory=scratch_stage1)
    """Stage 1: a short warm-up of the new token rows (a random model has no vocabulary to protect)."""
    stage2: VLMStage2Config = field(default_factory=scratch_stage2)
    """Stage 2: lr 1e-4 with the vision tower trained, 2 epochs. At 3e-4 the result hung on the seed
    (Refine3D Standard DirAcc 80.55 seed 0 vs 68.10 seed 1); at 1e-4 both seeds land within a point
    (80.22 / 81.06; docs/scaling.md). lr 1e-3 and 2e-3 stay at chance from scratch; the paper's 1e-5
    barely moves a random model. Short budgets (the ablation, the "can it see" test) train at 3e-4."""

    def __post_init__(self) -> None:
        if self.max_pixels < 32 * 32:
            raise ValueError(f"vlm.from_scratch.max_pixels must be >= 1024, got {self.max_pixels}")


VLM_RECIPES = ("auto", "paper", "from_scratch")


def cot_trained(use_cot: bool, cot_share: float) -> bool:
    """The one rule for whether Stage 2 showed the model any CoT (config, export and reports use it)."""
    return bool(use_cot) and cot_share > 0


def check_stage(cfg: Any, where: str) -> None:
    if not cfg.lr > 0 or not 0 <= cfg.warmup < 1 or not cfg.epochs > 0 or not 0 < cfg.subsample <= 1:
        raise ValueError(f"{where}: need lr > 0, 0 <= warmup < 1, epochs > 0, 0 < subsample <= 1")
    if cfg.weight_decay < 0 or cfg.grad_clip < 0 or cfg.max_steps < 0:
        raise ValueError(f"{where}: weight_decay, grad_clip and max_steps must be >= 0")


@dataclass
class VLMConfig:
    """The RefineAny3D VLM (stages `train_stage1`, `train_stage2`, `export_vlm`; refineany3d.vlm)."""

    model: str = "tiny"
    """Base checkpoint folder (e.g. a local Qwen3-VL-8B-Instruct download), or "tiny" to build the tiny random model."""
    tiny: TinyVLMConfig = field(default_factory=TinyVLMConfig)
    """Sizes of the tiny model (used only when model is "tiny")."""
    token_scheme: str = "factored"
    """factored = 3 direction + 3 magnitude tokens (paper); joint = 7 action tokens; plain = plain-text actions."""
    token_init: str = "semantic"
    """semantic = mean of the init phrase's sub-token rows (paper); random; anchor = the rows of anchor_word."""
    anchor_word: str = "depth"
    """The word whose embedding every token copies under anchor init."""
    use_cot: bool = True
    """Train on CoT + Action line; false = the "No CoT" ablation (Action line only)."""
    infer_use_cot: bool = True
    """Generate the CoT before the action at inference; false prefills "Action: " (skips the CoT)."""
    max_cot_tokens: int = 160
    """Free-text budget at inference; the direction token is forced at the latest after this many tokens."""
    max_pixels: int = 102400
    """Pixel budget per image; the rendered 336 crop is resized explicitly to the largest multiple of 32 that
    fits (320 at the default), so the processor never resizes silently."""
    batch_size: int = 8
    """Micro-batch per process."""
    grad_accum: int = 1
    """Gradient accumulation steps (effective batch = batch_size x grad_accum x processes)."""
    seed: int = 0
    """Seeds the tiny model, token init, subsampling and the data order."""
    gradient_checkpointing: bool = False
    """Recompute activations in the backward pass (less memory, ~30 % more compute)."""
    dtype: str = "auto"
    """auto = bf16 on CUDA, fp32 on CPU; or float32 / bfloat16."""
    attn_implementation: str = "auto"
    """auto = flash_attention_2 on CUDA when flash-attn is installed, else sdpa; or eager / sdpa."""
    checkpoint_every: int = 0
    """Save a resumable training state every this many optimiser steps (0 = only at the end)."""
    crop_root: str = "."
    """Folder samples.parquet's relative crop_path values are relative to."""
    decode_batch_size: int = 16
    """Objects per batched generate() call at inference and evaluation."""
    eval_max_samples: int = 64
    """Validation samples on which stage 2 reports DirAcc / FullAcc with and without CoT (0 = all)."""
    data_workers: int = 0
    """DataLoader worker processes rendering + encoding training samples (0 = in the training process)."""
    cpu_threads: int = 0
    """torch intra-op threads on CPU (0 = torch's default); 1 avoids the 5-10x slowdown of OpenMP
    oversubscription when other jobs share the cores."""
    export_dtype: str = "auto"
    """Weights dtype of the exported refiner: auto = bfloat16 for a real checkpoint, float32 for the tiny one."""
    stage1: VLMStage1Config = field(default_factory=VLMStage1Config)
    """Stage 1 hyper-parameters."""
    stage2: VLMStage2Config = field(default_factory=VLMStage2Config)
    """Stage 2 hyper-parameters."""
    recipe: str = "auto"
    """auto = from_scratch when model is "tiny", else paper; paper = stage1 / stage2 / max_pixels above (the
    paper's recipe for a pretrained checkpoint); from_scratch = the `from_scratch` section instead."""
    from_scratch: VLMRecipeConfig = field(default_factory=VLMRecipeConfig)
    """The from-scratch recipe of a randomly initialised model (see VLMRecipeConfig)."""

    def __post_init__(self) -> None:
        if not self.model:
            raise ValueError('vlm.model must be a checkpoint folder or "tiny"')
        choices = {
            "token_scheme": ("factored", "joint", "plain"),
            "token_init": ("semantic", "random", "anchor"),
            "dtype": ("auto", "float32", "bfloat16"),
            "export_dtype": ("auto", "float32", "bfloat16"),
            "attn_implementation": ("auto", "eager", "sdpa", "flash_attention_2"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"vlm.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.max_pixels < 32 * 32:
            raise ValueError(f"vlm.max_pixels must be >= 1024 (one 32x32 merged patch), got {self.max_pixels}")
        if self.recipe not in VLM_RECIPES:
            raise ValueError(f"vlm.recipe must be one of {VLM_RECIPES}, got {self.recipe!r}")
        for name in ("batch_size", "grad_accum", "decode_batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"vlm.{name} must be >= 1, got {getattr(self, name)}")
        if (
            self.max_cot_tokens < 0
            or self.checkpoint_every < 0
            or self.eval_max_samples < 0
            or self.cpu_threads < 0
            or self.data_workers < 0
        ):
            raise ValueError(
                "vlm.max_cot_tokens, checkpoint_every, eval_max_samples, cpu_threads and data_workers " "must be >= 0"
            )

    def trains_cot(self) -> bool:
        """Whether Stage 2 of the resolved recipe shows the model any CoT (use_cot and cot_share > 0)."""
        r = self.resolved()
        return cot_trained(r.use_cot, r.stage2.cot_share)

    def recipe_name(self) -> str:
        """The recipe this config trains with: "paper" or "from_scratch" (auto resolved by `model`)."""
        if self.recipe == "auto":
            return "from_scratch" if self.model == "tiny" else "paper"
        return self.recipe

    def resolved(self) -> VLMConfig:
        """This config with the chosen recipe's stage1 / stage2 / max_pixels in place (recipe fixed)."""
        name = self.recipe_name()
        if name == "paper":
            return replace(self, recipe="paper")
        r = self.from_scratch
        return replace(self, recipe=name, stage1=r.stage1, stage2=r.stage2, max_pixels=r.max_pixels)

    def with_stages(self, stage1: VLMStage1Config, stage2: VLMStage2Config) -> VLMConfig:
        """This config with other stage settings, written where its recipe takes them from (the
        from_scratch section too when it resolves to from_scratch), so that resolving it (again) keeps them."""
        cfg = replace(self, stage1=stage1, stage2=stage2)
        if self.recipe_name() == "from_scratch":
            cfg = replace(cfg, from_scratch=replace(self.from_scratch, stage1=stage1, stage2=stage2))
        return cfg


ABLATION_ROWS = (
    "default",
    "plain_text",
    "joint_tokens",
    "init_random",
    "init_anchor",
    "no_stage1",
    "no_cot",
    "with_cot",
    "vision_frozen",
)
TINY_ABLATION_ROWS = tuple(r for r in ABLATION_ROWS if r != "no_cot")
"""The rows for the tiny from-scratch recipe, which trains without the CoT: its CoT row is `with_cot`."""


@dataclass
class VLMAblationConfig:
    """The paper's ablation table at tiny scale (stage `evaluate_vlm_ablation`;
    refineany3d.experiments.vlm_ablation): each row changes one choice of the `vlm` recipe and trains
    on this fixed budget, once per seed."""

    rows: list[str] = field(default_factory=lambda: list(TINY_ABLATION_ROWS))
    """Rows to train, of ABLATION_ROWS (default, plain_text, joint_tokens, init_random, init_anchor,
    no_stage1, no_cot, with_cot, vision_frozen). no_cot removes the CoT from a recipe that trains on it
    (the paper's); with_cot adds it (cot_share 1) to one that does not (the tiny from-scratch recipe)."""
    seeds: list[int] = field(default_factory=lambda: [0, 1])
    """One training per seed and row (model init, token init, data order)."""
    stage1_steps: int = 20
    """Stage 1 optimiser steps of every row (0 = the recipe's epochs)."""
    stage2_steps: int = 1200
    """Stage 2 optimiser steps of every row: the fixed budget (batch vlm.batch_size). Above the tiny
    model's learning onset on the real task (600 steps stayed at chance; 3,000 reach val DirAcc 64-71),
    and 16 rows x seeds fit in about an hour on 2 cores."""
    eval_samples: int = 64
    """Stratified val samples every row is scored on (the same ones; 0 = all)."""
    stage2_lr: float = 3e-4
    """Stage 2 peak learning rate of every row (0 = the recipe's). The short budget needs more than the
    full recipe's 1e-4: at 1,200 steps lr 1e-4 left seed 1 below the onset (val DirAcc 52.38 vs 73.02
    for seed 0), while 3e-4 reached 63.49 / 69.84."""

    def __post_init__(self) -> None:
        bad = [r for r in self.rows if r not in ABLATION_ROWS]
        if bad or not self.rows:
            raise ValueError(f"vlm_ablation.rows: {bad or 'empty'} (known: {list(ABLATION_ROWS)})")
        if not self.seeds or self.stage1_steps < 0 or self.stage2_steps < 1 or self.eval_samples < 0:
            raise ValueError("vlm_ablation: need seeds, stage1_steps >= 0, stage2_steps >= 1, eval_samples >= 0")
        if self.stage2_lr < 0:
            raise ValueError(f"vlm_ablation.stage2_lr must be >= 0 (0 = the recipe's), got {self.stage2_lr}")


@dataclass
class CotEndpointConfig:
    """One OpenAI-compatible chat model of the `cot` stage (captioner VLM or composer LLM)."""

    base_url: str = "http://127.0.0.1:8000/v1"
    """Server root that `/chat/completions` is appended to (vLLM / SGLang / any OpenAI-compatible server)."""
    model: str = ""
    """Model name the server knows."""
    api_key_env: str = "REFINEANY3D_API_KEY"
    """Name of the environment variable holding the API key (unset = no Authorization header); never logged."""
    timeout_s: float = 120.0
    """Per-request timeout (seconds)."""
    max_retries: int = 4
    """Retries of a failed request (timeout, connection error, 408/409/425/429/5xx) with exponential backoff."""
    backoff_s: float = 1.0
    """First backoff delay; doubles per retry (capped at 60 s)."""
    temperature: float = 0.7
    """Sampling temperature (answers are cached, so a rerun is still deterministic)."""
    max_tokens: int = 400
    """Answer length cap (tokens)."""

    def __post_init__(self) -> None:
        if not self.base_url.startswith(("http://", "https://")):
            raise ValueError(f"cot endpoint base_url must be an http(s) URL, got {self.base_url!r}")
        if self.timeout_s <= 0 or self.backoff_s < 0 or self.max_retries < 0 or self.max_tokens < 1:
            raise ValueError("cot endpoint: timeout_s > 0, backoff_s >= 0, max_retries >= 0, max_tokens >= 1")
        if not 0.0 <= self.temperature <= 2.0:
            raise ValueError(f"cot endpoint temperature must be in [0, 2], got {self.temperature}")


@dataclass
class CotConfig:
    """Chain-of-thought targets (stage `cot`; paper App. "Chain-of-Thought Reasoning Targets")."""

    backend: str = "template"
    """template = the offline stand-ins (template captioner + template composer, named as such in
    every output); openai = the two OpenAI-compatible models below (a VLM captioner, a text LLM composer)."""
    seed: int = 0
    """Each sample's RNG is seeded from (seed, sample_id): framing, recall skip and phrasing."""
    framing_weights: dict[str, float] = field(default_factory=lambda: {"size": 0.4, "enclosure": 0.4, "mixed": 0.2})
    """Probabilities of the evidence framings size-only / enclosure-only / mixed (sum 1)."""
    recall_skip: float = 0.3
    """Probability that the world-knowledge Recall step is skipped."""
    max_attempts: int = 3
    """Compositions (and captions) tried per sample before an invalid one becomes a reject."""
    concurrency: int = 8
    """Parallel requests of the openai backend (threads)."""
    workers: int = 2
    """Processes of the template backend (1 = in the calling process); the output does not depend on it."""
    captioner: CotEndpointConfig = field(
        default_factory=lambda: CotEndpointConfig(
            model="Qwen/Qwen3-VL-235B-A22B-Instruct", temperature=0.2, max_tokens=80
        )
    )
    """The VLM that captions the crop (it sees the crop as a base64 image_url, never a wireframe)."""
    composer: CotEndpointConfig = field(
        default_factory=lambda: CotEndpointConfig(model="Qwen/Qwen3-235B-A22B-Instruct-2507")
    )
    """The text LLM that composes the four steps from the caption and the sample metadata."""

    def __post_init__(self) -> None:
        if self.backend not in ("template", "openai"):
            raise ValueError(f"cot.backend must be 'template' or 'openai', got {self.backend!r}")
        if set(self.framing_weights) != {"size", "enclosure", "mixed"}:
            raise ValueError(
                f"cot.framing_weights needs exactly size/enclosure/mixed, got {sorted(self.framing_weights)}"
            )
        if any(w < 0 for w in self.framing_weights.values()) or abs(sum(self.framing_weights.values()) - 1.0) > 1e-6:
            raise ValueError(f"cot.framing_weights must be >= 0 and sum to 1, got {self.framing_weights}")
        if not 0.0 <= self.recall_skip <= 1.0:
            raise ValueError(f"cot.recall_skip must be in [0, 1], got {self.recall_skip}")
        if self.max_attempts < 1 or self.concurrency < 1 or self.workers < 1:
            raise ValueError("cot.max_attempts, cot.concurrency and cot.workers must be >= 1")


@dataclass
class DetectorConfig:
    """The small monocular 3D detector (stages `detect`, `retrain`; refineany3d.detector): a CNN on
    the box crop + geometric features + a category embedding -> depth, dims, rotation, centre."""

    train: list[str] = field(default_factory=lambda: ["data/omni3d/Omni3D/*_train.json"])
    """Globs of the labelled dataset JSONs it trains on (the `retrain` stage swaps in auto-labels)."""
    val: list[str] = field(default_factory=lambda: ["data/omni3d/Omni3D/*_val.json"])
    """Globs of GT dataset JSONs scored after every epoch (reported only: the LAST epoch is kept, so
    a detector trained on auto-labels never selects on GT)."""
    predict: list[str] = field(
        default_factory=lambda: ["data/omni3d/Omni3D/*_val.json", "data/omni3d/Omni3D/*_test.json"]
    )
    """Globs of dataset JSONs whose images get predictions (one Omni3D results JSON per file)."""
    image_root: str = "data/omni3d"
    """Folder every image file_path is relative to."""
    boxes2d: str = "gt"
    """Where the test-time 2D boxes come from: gt (each annotation's own 2D box: the paper's
    "w/ GT 2D box" oracle setting) or the path of an Omni3D results JSON of 2D detections."""
    box2d_field: str = "tight"
    """Which GT 2D box: tight (visible pixels), trunc (projected cuboid clipped to the image), proj."""
    crop_size: int = 48
    """Side of the square crop the CNN sees (pixels; a multiple of 16)."""
    crop_margin: float = 1.3
    """Crop side = margin x the 2D box's longer side (refineany3d.render.CropTransform.around_box)."""
    width: list[int] = field(default_factory=lambda: [16, 32, 64, 96])
    """Channels of the stem and the three stride-2 stages."""
    embed_dim: int = 16
    """Category embedding size."""
    hidden: int = 192
    """Width of the two fully connected layers."""
    epochs: int = 10
    lr: float = 0.003
    """AdamW peak learning rate; 5% linear warm-up, cosine decay."""
    weight_decay: float = 0.0001
    batch_size: int = 128
    box_jitter: float = 0.05
    """Training 2D boxes are shifted by U(-a, a) x size and scaled by exp(U(-a, a)) (robustness to detected boxes)."""
    max_truncation: float = 0.5
    """Training labels with truncation above this are left out (counted as rejects)."""
    min_box_px: float = 4.0
    """2D boxes smaller than this (either side, inside the image) get no prediction (counted)."""
    max_train_objects: int = 0
    """Cap on training objects (seeded subset); 0 = all."""
    seed: int = 0
    threads: int = 2
    """torch intra-op threads."""

    def __post_init__(self) -> None:
        if self.box2d_field not in ("tight", "trunc", "proj"):
            raise ValueError(f"detector.box2d_field must be tight, trunc or proj, got {self.box2d_field!r}")
        if not self.train or not self.predict or not self.boxes2d:
            raise ValueError("detector.train, detector.predict and detector.boxes2d must not be empty")
        if self.crop_size < 16 or self.crop_size % 16:
            raise ValueError(f"detector.crop_size must be a multiple of 16 (>= 16), got {self.crop_size}")
        if len(self.width) != 4 or min(self.width) < 1:
            raise ValueError(f"detector.width must be 4 positive channel counts, got {self.width}")
        if self.epochs < 1 or self.batch_size < 1 or self.lr <= 0 or self.threads < 1:
            raise ValueError("detector.epochs, batch_size, threads must be >= 1 and lr > 0")
        if not 0 <= self.box_jitter < 0.5 or self.crop_margin < 1.0 or self.max_train_objects < 0:
            raise ValueError("detector.box_jitter must be in [0, 0.5), crop_margin >= 1, max_train_objects >= 0")


@dataclass
class DegradeConfig:
    """How the synthetic (exact) depth map is degraded to look like a depth foundation model's output."""

    scale_sigma: float = 0.10
    """Per-image global scale bias: depth x exp(N(0, sigma)) (monocular metric depth is off by a scale)."""
    far_bias: float = 0.04
    """Depth-dependent bias: depth x (1 + far_bias x log(depth / ref_depth)) (compression / stretch with range)."""
    ref_depth: float = 5.0
    """Reference depth (metres) of far_bias, where it is zero."""
    edge_blur_px: int = 7
    """Box-filter size at depth discontinuities: foreground and background mix at object edges."""
    edge_threshold: float = 0.05
    """A pixel is on an edge when the relative depth jump to a neighbour exceeds this."""
    noise_rel: float = 0.02
    """Per-pixel multiplicative noise: x (1 + N(0, noise_rel)), spatially smoothed over noise_px."""
    noise_px: int = 5
    seed: int = 0
    """Per-image RNG = (seed, image id)."""

    def __post_init__(self) -> None:
        if min(self.scale_sigma, self.noise_rel, self.edge_threshold) < 0 or self.ref_depth <= 0:
            raise ValueError("autolabel.degrade: sigmas / thresholds must be >= 0 and ref_depth > 0")
        if self.edge_blur_px < 1 or self.noise_px < 1:
            raise ValueError("autolabel.degrade.edge_blur_px and noise_px must be >= 1")


@dataclass
class AutolabelConfig:
    """The auto-labeler (stage `autolabel`; refineany3d.autolabel): LabelAny3D / OVMono3D-GEO-style
    lifting of 2D boxes to 3D boxes with a depth map (docs/custom_data.md, "Depth maps")."""

    inputs: list[str] = field(
        default_factory=lambda: [
            "data/omni3d/Omni3D/*_train.json",
            "data/omni3d/Omni3D/*_val.json",
            "data/omni3d/Omni3D/*_test.json",
        ]
    )
    """Globs of dataset JSONs whose 2D boxes (and category names) are lifted."""
    image_root: str = "data/omni3d"
    priors_from: list[str] = field(default_factory=lambda: ["data/omni3d/Omni3D/*_train.json"])
    """Dataset JSONs whose per-category median dims are the size priors (a STAND-IN for the
    world-knowledge size priors of LabelAny3D); or priors_file."""
    priors_file: str = ""
    """Optional JSON {category name: [w, h, l]} that replaces priors_from."""
    depth_source: str = "synthetic_degraded"
    """synthetic_degraded: each image's exact depth map (image `depth_path`), degraded per `degrade`;
    files: a depth model's output, read from depth_dir (or the image's `depth_path`), used as is."""
    depth_dir: str = ""
    """files: folder of <image file stem>.png (uint16, metres x depth_png_scale) or .npy (float metres)."""
    depth_png_scale: float = 256.0
    """PNG depth value per metre (the synthetic maps: 256)."""
    box2d_field: str = "tight"
    """Which GT 2D box is lifted: tight, trunc or proj."""
    inner_fraction: float = 0.5
    """Surface depth is read in the box's central region of this fraction of its width and height."""
    surface_percentile: float = 30.0
    """Robust statistic of the region's depths (a low percentile favours the object over background)."""
    dims: str = "prior"
    """prior: category median dims; fit: the prior scaled so the projected cuboid's height matches the 2D box."""
    yaw: str = "fit"
    """fit: the allocentric yaw whose projected envelope best matches the 2D box (IoU, mod pi); zero: facing the
    camera."""
    yaw_steps: int = 24
    """Yaw candidates over [0, pi) for yaw: fit."""
    refine_backend: str = "fusion:models/fusion_autolabel.json"
    """Backend that refines the training auto-labels in the `retrain` stage (a refine.backends spec);
    the default is scene fusion calibrated on the auto-labeler's own val labels (stage
    calibrate_fusion_autolabel)."""
    retrain_seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    """Detector seeds of the `retrain` stage: each trains both detectors (auto-labels, refined);
    the retrain gain is reported per seed, and counts only where every seed shows it."""
    degrade: DegradeConfig = field(default_factory=DegradeConfig)

    def __post_init__(self) -> None:
        if self.depth_source not in ("synthetic_degraded", "files"):
            raise ValueError(f"autolabel.depth_source must be synthetic_degraded or files, got {self.depth_source!r}")
        if self.dims not in ("prior", "fit") or self.yaw not in ("fit", "zero"):
            raise ValueError("autolabel.dims must be prior|fit and autolabel.yaw fit|zero")
        if self.box2d_field not in ("tight", "trunc", "proj"):
            raise ValueError(f"autolabel.box2d_field must be tight, trunc or proj, got {self.box2d_field!r}")
        if not 0 < self.inner_fraction <= 1 or not 0 <= self.surface_percentile <= 100:
            raise ValueError("autolabel.inner_fraction must be in (0, 1], surface_percentile in [0, 100]")
        if self.yaw_steps < 1 or self.depth_png_scale <= 0 or not self.inputs:
            raise ValueError("autolabel.yaw_steps >= 1, depth_png_scale > 0 and inputs non-empty")
        seeds = list(self.retrain_seeds)
        if not seeds or len(set(seeds)) != len(seeds) or any(not isinstance(v, int) or v < 0 for v in seeds):
            raise ValueError(f"autolabel.retrain_seeds must be distinct integers >= 0, at least one, got {seeds}")


@dataclass
class ExperimentsConfig:
    """The downstream experiments of the `evaluate` stage (refineany3d.experiments): closed-set
    detector refinement, auto-label retraining, convergence, oracle study, and the shift study."""

    test: list[str] = field(default_factory=lambda: ["data/omni3d/Omni3D/*_test.json"])
    """Globs of the GT test files (one per sub-dataset) the AP3D is computed on."""
    image_root: str = "data/omni3d"
    backends: list[str] = field(
        default_factory=lambda: [
            "gainhead:models/gain_head/seed0.json",
            "gainhead:models/gain_head/seed1.json",
            "gainhead:models/gain_head/seed2.json",
            "gainhead:models/gain_head_cf1/seed0.json",
            "gainhead:models/gain_head_cf1/seed1.json",
            "gainhead:models/gain_head_cf1/seed2.json",
            "fusion:models/fusion.json",
            "regressor:models/scene_regressor.json",
            "models/decision.onnx",
            "models/decision_cam.onnx",
            "models/decision_coupled.onnx",
            "gated:models/decision.onnx",
            "gated:models/decision_coupled.onnx",
            "geometric",
            "vlm-nocot:models/refiner",
        ]
    )
    """Refinement backends of the closed-set table, in order (refineany3d.refine.backends specs;
    gated:<model> = the model behind its val-calibrated abstention gate, refineany3d.refine.backends.gated)."""
    optional: list[str] = field(default_factory=lambda: ["vlm-nocot:models/refiner"])
    """Backends skipped (and reported as absent) when their model is not there."""
    convergence_backends: list[str] = field(
        default_factory=lambda: ["models/decision.onnx", "models/decision_coupled.onnx"]
    )
    """Backends of the forced-K sweep and the self-termination shares (optional ones may be absent)."""
    convergence_k: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4])
    t_max: int = 2
    kitti_dataset: str = "SynthStreet"
    """Sub-dataset (info.name) also scored with the KITTI R40 protocol after `convert to-kitti`."""
    groups: dict[str, list[str]] = field(
        default_factory=lambda: {"Omni3D_Out": ["SynthStreet"], "Omni3D_In": ["SynthRoom", "SynthTabletop"]}
    )
    """Pooled summary rows (name -> sub-dataset names), as Omni3D's In / Out rows."""
    oracle_match_iou: float = 0.5
    """Predictions without an ann_id are matched to GT by greedy 3D IoU at this threshold (paper App.)."""
    gate_models: list[str] = field(default_factory=lambda: ["models/decision.onnx", "models/decision_coupled.onnx"])
    """CNN models whose abstention gate is calibrated on val (stage calibrate_gate; backend "gated:<model>")."""
    gallery: int = 8
    """Objects in the before/after gallery (red = input, green = refined): the biggest depth moves."""
    gallery_backend: str = "models/decision.onnx"
    """Whose refinements the gallery shows (one of backends)."""
    threads: int = 2
    chunk: int = 256
    """Objects refined together (one batched decide per step)."""

    def __post_init__(self) -> None:
        if self.gallery < 0:
            raise ValueError(f"experiments.gallery must be >= 0, got {self.gallery}")
        if not self.test or not self.backends:
            raise ValueError("experiments.test and experiments.backends must not be empty")
        if self.t_max < 1 or any(k < 0 for k in self.convergence_k) or self.threads < 1 or self.chunk < 1:
            raise ValueError("experiments.t_max, threads, chunk >= 1 and convergence_k >= 0")
        if not 0 < self.oracle_match_iou <= 1:
            raise ValueError(f"experiments.oracle_match_iou must be in (0, 1], got {self.oracle_match_iou}")


@dataclass
class CoupledConfig:
    """The decision model trained on COUPLED perturbations (stage `train_coupled`): the perturb
    stage's samples with the box's dims, yaw and lateral position also jittered the way the
    detector errs on the val split, the target still the depth correction (closes the shift of
    paper App. A.2). Training itself uses the `decision` section."""

    dims: bool = True
    """Jitter dims by the detector's log-dims residuals."""
    yaw: bool = True
    """Jitter the allocentric yaw by the detector's yaw residuals."""
    lateral: bool = True
    """Jitter the projected centre by the detector's offset residuals (box units), at fixed depth."""
    strength: float = 1.0
    """Residuals are multiplied by this (0 = the depth-only samples)."""
    seed: int = 0
    epochs: int | None = None
    """Training epochs of the coupled model; None = decision.epochs (the same recipe). The demo
    profile trains it briefly: its row is a comparison, not the demo's model."""

    def __post_init__(self) -> None:
        if self.strength < 0:
            raise ValueError(f"coupled.strength must be >= 0, got {self.strength}")
        if self.epochs is not None and self.epochs < 1:
            raise ValueError(f"coupled.epochs must be >= 1 or null, got {self.epochs}")


@dataclass
class CamawareConfig:
    """The camera-aware decision CNN (stage `train_camaware`; issue 12, item 5): the `decision`
    recipe on the same samples with decision.context on (f-normalised ray channels, the crop's
    angular size and log(d / s_obj) as inputs), so that it is the image-only model's paired twin."""

    epochs: int | None = None
    """Training epochs; None = decision.epochs (the same recipe, the same budget). The demo profile
    trains it briefly: its row is a comparison, not the demo's model."""

    def __post_init__(self) -> None:
        if self.epochs is not None and self.epochs < 1:
            raise ValueError(f"camaware.epochs must be >= 1 or null, got {self.epochs}")


@dataclass
class DetboxConfig:
    """The decision CNN trained on the detector's own boxes (stages detbox_samples, train_detbox;
    issue 12, item 2 for the visual model): the camera-aware recipe, with a share of every epoch
    drawn from the CROSS-FITTED detector boxes of the train split (and copies moved by each action),
    each labelled with the action that raises its 3D IoU with GT the most."""

    share: float = 0.5
    """Share of every epoch's training rows drawn from the detector-box samples (the rest: the paper's
    perturbed-GT slot samples, so that Refine3D holds); the epoch length stays decision's budget."""
    label_margin: float = 0.01
    """A state is labelled with its best move only when that move raises the 3D IoU by more than this
    (IoU, 0..1), else `<depth_ok>`: abstention learnt from the labels. Set a priori, not tuned."""
    with_moves: bool = True
    """Also add each box moved by each of the 6 moving actions (the states a second call meets)."""
    epochs: int | None = None
    """Training epochs; None = decision.epochs (the camera-aware twin's budget)."""
    extra_seeds: list[int] = field(default_factory=lambda: [1, 2])
    """Further decision.seed values (stage detbox_seeds), each trained with the same recipe and scored
    once on the closed set; with decision.seed they are the protocol's 3 seeds."""

    def __post_init__(self) -> None:
        if any(not isinstance(s, int) or s < 0 for s in self.extra_seeds):
            raise ValueError(f"detbox.extra_seeds must be non-negative integers, got {self.extra_seeds}")
        if not 0.0 <= self.share < 1.0:
            raise ValueError(f"detbox.share must be in [0, 1), got {self.share}")
        if not 0.0 <= self.label_margin < 1.0:
            raise ValueError(f"detbox.label_margin must be in [0, 1), got {self.label_margin}")
        if self.epochs is not None and self.epochs < 1:
            raise ValueError(f"detbox.epochs must be >= 1 or null, got {self.epochs}")


@dataclass
class SceneCNNConfig:
    """The scene-aware decision CNN (stages scene_samples, train_scenecnn, scenecnn_seeds; issue 12,
    item 4): the detector-box recipe (`detbox`) with the scene fusion's opinions as further inputs;
    its own budget, since the scene rows are what it learns from (label_margin, with_moves and the
    seeds are detbox's)."""

    share: float | None = 0.8
    """Share of every epoch's training rows drawn from the scene samples; None = detbox.share. 0.8 with
    8 epochs was chosen on val over detbox's 0.5 with 5 (the val closed set under the per-dataset gate)."""
    epochs: int | None = 8
    """Training epochs; None = the detbox recipe's (detbox.epochs, else decision.epochs)."""

    def __post_init__(self) -> None:
        if self.share is not None and not 0.0 <= self.share < 1.0:
            raise ValueError(f"scenecnn.share must be in [0, 1) or null, got {self.share}")
        if self.epochs is not None and self.epochs < 1:
            raise ValueError(f"scenecnn.epochs must be >= 1 or null, got {self.epochs}")


@dataclass
class ReportConfig:
    """The report (stage `report`): reports/index.html, self-contained."""

    title: str = "RefineAny3D on the embedded synthetic benchmark"
    """The page title."""
    max_categories: int = 30
    """Categories in the per-category AP chart (most frequent test classes first)."""

    def __post_init__(self) -> None:
        if self.max_categories < 1:
            raise ValueError(f"report.max_categories must be >= 1, got {self.max_categories}")


@dataclass
class FlowsConfig:
    """Prefect orchestration of the whole pipeline (flows/pipeline.py; docs/orchestration.md). No DVC
    stage reads this section: `dvc repro` runs the same stage functions without Prefect."""

    runner: str = "threads"
    """Task runner of the shard fan-out (semantic_filter, perturb, cot): threads (Prefect's
    ThreadPoolTaskRunner) or dask (prefect-dask's DaskTaskRunner)."""
    dask_address: str = ""
    """dask: address of a running scheduler (tcp://host:8786); "" = a LocalCluster of dask_workers."""
    dask_workers: int = 2
    """dask without an address: LocalCluster worker processes (1 thread each); threads: pool size."""
    semantic_shards: int = 4
    """Shards of the semantic_filter fan-out (images with crc32(path) % shards == k)."""
    cot_shards: int = 4
    """Shards of the cot fan-out (by annotation)."""
    remote_retries: int = 3
    """Retries of the tasks that call remote models (semantic filter, CoT, VLM refinement), taken
    only on transient errors (server unreachable, timeouts, 429 / 5xx after the client's own retries)."""
    remote_retry_delays_s: list[float] = field(default_factory=lambda: [10.0, 60.0, 300.0])
    """Delay before retry 1, 2, ... (the last one repeats)."""
    stage_retries: int = 0
    """Retries of the local stages (a deterministic failure fails again: 0)."""
    flow_retries: int = 0
    """Whole-flow retries; stages that completed earlier in the same flow run are cached (per-run
    cache), so a retry resumes at the failed stage."""

    def __post_init__(self) -> None:
        if self.runner not in ("threads", "dask"):
            raise ValueError(f"flows.runner must be threads or dask, got {self.runner!r}")
        if min(self.dask_workers, self.semantic_shards, self.cot_shards) < 1:
            raise ValueError("flows.dask_workers, semantic_shards and cot_shards must be >= 1")
        if min(self.remote_retries, self.stage_retries, self.flow_retries) < 0:
            raise ValueError("flows.remote_retries, stage_retries and flow_retries must be >= 0")
        if not self.remote_retry_delays_s or min(self.remote_retry_delays_s) < 0:
            raise ValueError("flows.remote_retry_delays_s must be a non-empty list of delays >= 0")


@dataclass
class AutolabelJobConfig:
    """The scheduled auto-labeling job (flows/autolabel.py; refineany3d.jobs): inbox -> auto-label
    (refineany3d.autolabel, lift settings from the `autolabel` section) -> refine -> outbox, with a
    SQLite ledger so no image is processed twice or lost (docs/orchestration.md)."""

    inbox: str = "runs/autolabel/inbox"
    """Folder of new images, each with a sidecar <stem>.json (K + 2D boxes, or upstream predictions)."""
    outbox: str = "runs/autolabel/outbox"
    """Refined Omni3D results JSON per image: <stem>-<hash12>.json."""
    ledger: str = "runs/autolabel/ledger.sqlite"
    """SQLite (WAL) ledger: one row per processed image content hash, plus an event log."""
    work_dir: str = "runs/autolabel/work"
    """Per-item scratch (the one-image dataset and auto-label JSONs)."""
    backend: str = "models/decision.onnx"
    """Refinement backend spec (refineany3d.refine.backends.make_decider), e.g. vllm:http://host:8000/v1."""
    t_max: int = 2
    threads: int = 2
    priors_from: list[str] = field(default_factory=lambda: ["data/omni3d/Omni3D/*_train.json"])
    """Dataset JSONs whose per-category median dims are the lift's size priors (or autolabel.priors_file)."""
    cron: str = "0 * * * *"
    """Schedule of the deployment (`python -m flows.autolabel --serve`), evaluated in `timezone`."""
    timezone: str = "UTC"
    lease_s: float = 3600.0
    """A claim older than this is taken over even when its owner cannot be checked (another host)."""
    max_attempts: int = 3
    """An image that failed this many times stays `failed` in the ledger (listed by --status) until reset."""
    retries: int = 2
    """Prefect retries of one image's task on transient errors (remote refinement backend)."""
    retry_delay_s: float = 30.0
    max_items: int = 0
    """Images per run at most; 0 = all new ones."""

    def __post_init__(self) -> None:
        if not self.inbox or not self.outbox or not self.ledger or not self.backend:
            raise ValueError("autolabel_job.inbox, outbox, ledger and backend must not be empty")
        if len(self.cron.split()) != 5:
            raise ValueError(f"autolabel_job.cron must have 5 fields (min hour day month weekday), got {self.cron!r}")
        if self.t_max < 1 or self.threads < 1 or self.max_attempts < 1 or self.max_items < 0:
            raise ValueError("autolabel_job.t_max, threads, max_attempts >= 1 and max_items >= 0")
        if self.lease_s <= 0 or self.retries < 0 or self.retry_delay_s < 0:
            raise ValueError("autolabel_job.lease_s > 0, retries >= 0, retry_delay_s >= 0")


@dataclass
class SceneConfig:
    """The scene-fusion refiner (stages calibrate_fusion, ceilings; refineany3d.refine.scene /
    fusion): the ground plane of each image, fitted from the detector's boxes, as a second opinion
    on depth. Priors come from the train split's GT; everything else is calibrated on val."""

    priors: dict[str, dict] = field(
        default_factory=lambda: {
            "KITTI": {"height": 1.65, "height_sd": 0.1, "pitch": 0.0, "pitch_sd": 0.02, "roll_sd": 0.01}
        }
    )
    """Fixed ground priors (camera height m, pitch / roll rad) of datasets with no training images
    (by info.name); a dataset with train GT gets its prior fitted there instead."""
    default: str = ""
    """The calibration used for a dataset the model does not know ("" = never move there)."""
    shrinks: list[float] = field(default_factory=lambda: [0.5, 0.75, 1.0])
    """Grid of the share of the fused move that is made (chosen per dataset on val AP3D)."""
    margins: list[float] = field(default_factory=lambda: [0.0, 0.01, 0.02, 0.04])
    """Grid of the minimum |log d_f / d| for a move (chosen per dataset on val AP3D)."""
    n_boot: int = 500
    """Paired image-bootstrap replicates of the CIs (val selection check, closed-set CIs)."""
    seed: int = 0
    crossfit_folds: int = 4
    """K of the cross-fitted detectors on the train split (stage crossfit): each train object gets a
    box from a detector trained on the other K - 1 folds."""
    crossfit_seed: int = 0
    """Seed of the fold assignment and of the fold detectors' initialisation."""
    ridges: list[float] = field(default_factory=lambda: [1.0, 10.0, 100.0, 1000.0])
    """Ridge strengths of the scene regressor (stage train_regressor), chosen per dataset by val MSE."""

    def __post_init__(self) -> None:
        if not self.shrinks or any(not 0 < s <= 1.5 for s in self.shrinks):
            raise ValueError(f"scene.shrinks must be non-empty values in (0, 1.5], got {self.shrinks}")
        if not self.margins or any(m < 0 for m in self.margins):
            raise ValueError(f"scene.margins must be non-empty values >= 0, got {self.margins}")
        if self.n_boot < 10:
            raise ValueError(f"scene.n_boot must be >= 10, got {self.n_boot}")
        if not self.ridges or any(r < 0 for r in self.ridges):
            raise ValueError(f"scene.ridges must be non-empty values >= 0, got {self.ridges}")
        if self.crossfit_folds < 2:
            raise ValueError(f"scene.crossfit_folds must be >= 2, got {self.crossfit_folds}")
        for name, p in self.priors.items():
            if not isinstance(p, dict) or float(p.get("height", 0)) <= 0:
                raise ValueError(f"scene.priors.{name} needs a positive height, got {p}")


GAIN_HEAD_PLANS = ("fused", "row", "center")  # refine.gainhead.PLANS (config sits below refine; a test ties them)


@dataclass
class GainHeadConfig:
    """The per-action IoU-gain head (stage train_gain_head; refineany3d.refine.gainhead): per
    sub-dataset an MLP from the scene regressor's features to each action's change of 3D IoU,
    trained on the cross-fitted detector boxes (stage crossfit) and their action-moved copies."""

    hidden: list[int] = field(default_factory=lambda: [64, 64])
    """Hidden layer widths of the MLP."""
    epochs: int = 30
    """Passes over the training states (one-cycle learning-rate schedule)."""
    lr: float = 3e-3
    """Peak AdamW learning rate."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    batch: int = 512
    """States per optimiser step."""
    margins: list[float] = field(default_factory=lambda: [0.0, 0.01, 0.02, 0.04, 0.06, 0.08])
    """Grid of the minimum predicted IoU gain of the best move (chosen per dataset on val AP3D)."""
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    """One model per seed (initialisation and batch order), each scored in the closed set."""
    min_train_objects: int = 50
    """A sub-dataset with fewer matched train boxes gets no head (it never moves)."""
    min_val_objects: int = 10
    """... and likewise with fewer matched val boxes to choose its margin on."""
    plans: list[str] = field(default_factory=list)
    """Scene plans the head also scores beside the 6 fixed moves (refine.gainhead.PLANS: `fused`, `row`,
    `center`); a chosen plan moves the box to its depth with the token of that move. [] = the paper's steps only."""

    def __post_init__(self) -> None:
        if self.min_train_objects < 1 or self.min_val_objects < 1:
            raise ValueError("gain_head.min_train_objects and min_val_objects must be >= 1")
        if any(p not in GAIN_HEAD_PLANS for p in self.plans) or len(set(self.plans)) != len(self.plans):
            raise ValueError(f"gain_head.plans must be distinct names of {list(GAIN_HEAD_PLANS)}, got {self.plans}")
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise ValueError(f"gain_head.hidden must be non-empty positive widths, got {self.hidden}")
        if self.epochs < 1 or self.batch < 1 or self.lr <= 0 or self.weight_decay < 0:
            raise ValueError("gain_head: epochs and batch must be >= 1, lr > 0, weight_decay >= 0")
        if not self.margins or any(m < 0 for m in self.margins):
            raise ValueError(f"gain_head.margins must be non-empty values >= 0, got {self.margins}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"gain_head.seeds must be non-empty and distinct, got {self.seeds}")


@dataclass
class VisualHeadConfig:
    """The visual IoU-gain head (stage train_visual_head; refineany3d.refine.visualhead): the gain
    head's scene features plus a decision CNN's action probabilities on the rendered crop, trained
    on the cross-fitted detector boxes AND the train split's perturbed-GT slot samples. The MLP and
    the closed-set margin grid are gain_head's."""

    cnn: str = "models/decision_cam.onnx"
    """The decision model whose probabilities on the crop are inputs (the stand-in for the VLM)."""
    slot_max_objects: int = 1000
    """Annotations per train file whose 9 perturbed-GT slot samples join the training states."""
    val_slot_max_objects: int = 300
    """Annotations per val file whose slot samples choose the margin of boxes without a detector score."""
    slot_seed: int = 0
    """Seed of the slot samples' draw and subset (the perturb stage's draw, on train / val files only)."""
    margins_no_score: list[float] = field(default_factory=lambda: [0.0, 0.01, 0.02, 0.04, 0.06, 0.08])
    """Grid of the margin for boxes without a detector score (chosen per dataset on val slot DirAcc)."""
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    """One model per seed, each scored in the closed set."""
    plans: list[str] = field(default_factory=list)
    """Also train plans_seed<s>.json: the visual head that scores these scene plans (gain_head.plans'
    names) beside the 6 moves, backend gain-head-visual-plans; [] = steps only."""

    def __post_init__(self) -> None:
        if not self.cnn:
            raise ValueError("visual_head.cnn must name a decision model")
        if any(p not in GAIN_HEAD_PLANS for p in self.plans) or len(set(self.plans)) != len(self.plans):
            raise ValueError(f"visual_head.plans must be distinct names of {list(GAIN_HEAD_PLANS)}, got {self.plans}")
        if self.slot_max_objects < 1 or self.val_slot_max_objects < 1:
            raise ValueError("visual_head.slot_max_objects and val_slot_max_objects must be >= 1")
        if not self.margins_no_score or any(m < 0 for m in self.margins_no_score):
            raise ValueError(f"visual_head.margins_no_score must be non-empty values >= 0, got {self.margins_no_score}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"visual_head.seeds must be non-empty and distinct, got {self.seeds}")


@dataclass
class RealTrainingConfig:
    """Training on real annotations next to the synthetic data (stages `filter_real` ...
    `train_real`; refineany3d.experiments.real_training): any Omni3D-format JSONs (the KITTI
    conversion gives one) run through the same filter, semantic filter, perturb and CoT stages as
    the synthetic data, then a decision model trained on the mix is compared with its
    synthetic-only twin (same budget, same seed) on held-out real frames."""

    sources: list[dict] = field(
        default_factory=lambda: [
            {"dataset": "data/kitti/kitti_tiny101_train.json", "image_root": "../shared/data/real/kitti_tiny101"}
        ]
    )
    """Real training datasets: [{dataset: Omni3D JSON, image_root: folder its file_paths are relative to}]."""
    test: list[dict] = field(
        default_factory=lambda: [
            {"dataset": "data/kitti/kitti_tiny101_test.json", "image_root": "../shared/data/real/kitti_tiny101"}
        ]
    )
    """Held-out real frames both twins are scored on (Refine3D protocol); never a training frame."""
    real_share: float = 0.25
    """Share of the mixed model's training samples per epoch drawn (with replacement) from the real rows."""
    samples_per_epoch: int = 8000
    """Training samples per epoch of BOTH twins (the synthetic-only twin: all synthetic): the equal budget."""
    epochs: int = 2
    """Epochs of both twins."""
    seeds: list[int] = field(default_factory=lambda: [0, 1])
    """One pair of twins per seed (init, data order, synthetic subset, augmentation)."""
    standard_max_objects: int = 200
    """Objects of the synthetic Refine3D Standard split the twins are also scored on (seeded; 0 = all)."""
    variants: dict[str, dict] = field(default_factory=lambda: {"sim2real_aug": {"noise_sd": 0.03, "jpeg_prob": 0.5}})
    """Sim-to-real candidates: name -> decision.augment overrides; each a synthetic-only twin at the same budget."""

    def __post_init__(self) -> None:
        for what, entries in (("sources", self.sources), ("test", self.test)):
            if not entries or any(not isinstance(e, dict) or {"dataset", "image_root"} - set(e) for e in entries):
                raise ValueError(f"real_training.{what}: need a list of {{dataset, image_root}}, got {entries}")
        if not 0.0 < self.real_share < 1.0:
            raise ValueError(f"real_training.real_share must be in (0, 1), got {self.real_share}")
        known = {f.name for f in fields(DecisionAugmentConfig)}
        for name, over in self.variants.items():
            if name in ("synthetic", "mixed") or not isinstance(over, dict) or set(over) - known:
                raise ValueError(f"real_training.variants.{name}: a new name -> decision.augment keys {sorted(known)}")
            DecisionAugmentConfig(**over)  # its values validate
        if self.samples_per_epoch < 1 or self.epochs < 1 or not self.seeds or self.standard_max_objects < 0:
            raise ValueError("real_training: need samples_per_epoch, epochs >= 1, seeds, standard_max_objects >= 0")


@dataclass
class HeldoutConfig:
    """The held-out real check (stage evaluate_heldout; refineany3d.experiments.heldout): frames
    never tuned on, scored once at the end with the Refine3D protocol."""

    nuscenes_info: str = "../shared/data/real/mmdetection3d/demo/data/nuscenes/n015-2018-07-24-11-22-45+0800.pkl"
    """mmdetection3d nuScenes info file (info_version 1.1, cam_instances); its images lie beside it."""
    backends: list[str] = field(
        default_factory=lambda: [
            "models/decision.onnx",
            "models/real_training/synthetic_seed0",
            "models/real_training/synthetic_seed1",
            "models/real_training/mixed_seed0",
            "models/real_training/mixed_seed1",
            "geometric",
            "always-ok",
        ]
    )
    """Backends scored (a model path that does not exist is skipped and reported)."""

    def __post_init__(self) -> None:
        if not self.backends:
            raise ValueError("heldout.backends must not be empty")


@dataclass
class Params:
    """All sections of params.yaml."""

    data: DataConfig = field(default_factory=DataConfig)
    kitti: KittiConfig = field(default_factory=KittiConfig)
    viz: VizConfig = field(default_factory=VizConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    perturb: PerturbConfig = field(default_factory=PerturbConfig)
    semantic_filter: SemanticFilterConfig = field(default_factory=SemanticFilterConfig)
    decision: DecisionConfig = field(default_factory=DecisionConfig)
    export: ExportConfig = field(default_factory=ExportConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    refine3d: Refine3DConfig = field(default_factory=Refine3DConfig)
    cot: CotConfig = field(default_factory=CotConfig)
    vlm: VLMConfig = field(default_factory=VLMConfig)
    vlm_ablation: VLMAblationConfig = field(default_factory=VLMAblationConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    autolabel: AutolabelConfig = field(default_factory=AutolabelConfig)
    experiments: ExperimentsConfig = field(default_factory=ExperimentsConfig)
    coupled: CoupledConfig = field(default_factory=CoupledConfig)
    camaware: CamawareConfig = field(default_factory=CamawareConfig)
    detbox: DetboxConfig = field(default_factory=DetboxConfig)
    scenecnn: SceneCNNConfig = field(default_factory=SceneCNNConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    gain_head: GainHeadConfig = field(default_factory=GainHeadConfig)
    visual_head: VisualHeadConfig = field(default_factory=VisualHeadConfig)
    real_training: RealTrainingConfig = field(default_factory=RealTrainingConfig)
    heldout: HeldoutConfig = field(default_factory=HeldoutConfig)
    report: ReportConfig = field(default_factory=ReportConfig)
    flows: FlowsConfig = field(default_factory=FlowsConfig)
    autolabel_job: AutolabelJobConfig = field(default_factory=AutolabelJobConfig)

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> Params:
        return build_dataclass(cls, raw, "params")

    @classmethod
    def from_yaml(cls, path: str | Path = "params.yaml") -> Params:
        return cls.from_dict(yaml.safe_load(Path(path).read_text()) or {})


def build_dataclass(cls: type, raw: dict[str, Any], where: str) -> Any:
    """Instantiate cls from a nested dict, recursing into dataclass fields; unknown keys raise."""
    if not isinstance(raw, dict):
        raise ValueError(f"{where} must be a mapping, got {type(raw).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = set(raw) - set(known)
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)} (known: {sorted(known)})")
    kwargs = {}
    for name, value in raw.items():
        ftype = known[name].type
        sub = globals().get(ftype) if isinstance(ftype, str) else ftype
        kwargs[name] = build_dataclass(sub, value, f"{where}.{name}") if is_dataclass(sub) else value
    return cls(**kwargs)
