# RefineAny3D pipeline parameters. Each top-level section is one dataclass in
# src/refineany3d/config.py (the docstrings there say what every key means); an unknown key is
# an error. Override one value for a run with `dvc exp run -S section.key=value`.

data:
  # The embedded default dataset (stage `data` = `refineany3d synth`, docs/synthetic.md): three
  # procedurally rendered Omni3D-format sub-datasets SynthStreet / SynthRoom / SynthTabletop in
  # data/omni3d (ROOT/Omni3D/<Name>_<split>.json, images and depth maps under ROOT).
  preset: demo           # image size + split plan: tiny (CI, 160x120), demo (640x480), full (640x480)
  images: 900            # scenes per sub-dataset, 70/10/20 train/val/test (+ 60 test scenes x 3 novel cameras)
  seed: 0                # same seed -> byte-identical images and JSON
  workers: 2             # render processes; the output does not depend on it

kitti:
  # Real KITTI-layout folders (ROOT/training/{image_2,label_2,calib}), name -> path relative to
  # the repository. The defaults are the project's shared real frames (see ../shared/data/real).
  roots:
    kitti_pr653: ../shared/data/real/kitti_openpcdet_pr653/data/kitti
    kitti_mmdet3d: ../shared/data/real/kitti_reconstructed_from_mmdet3d
    kitti_tiny101: ../shared/data/real/kitti_tiny101   # 50 real frames, per-frame calib, several resolutions
  # Fixed parts of a root by frame id (inclusive), written as data/kitti/<name>_<part>.json; never reshuffled.
  partitions:
    kitti_tiny101: {train: ["000000", "000034"], test: ["000035", "000049"]}
  # KITTI result folders (16-column rows with scores) drawn as predictions on a root.
  results:
    kitti_pr653: ../shared/data/real/kitti_pointgnn_results/results/data
    kitti_mmdet3d: ../shared/data/real/kitti_pointgnn_results/results/data
  split: training        # sub-folder holding image_2 / label_2 / calib
  cam_offset: p2         # camera-2 offset: p2 = K^-1 P2[:,3] (default) or none

viz:
  min_score: 0.0         # predictions below this score are not drawn
  max_images: 0          # per dataset; 0 = all

filter:
  # Omni3D dataset JSONs to flatten (globs, relative to the repo); default = the data stage's outs.
  inputs:
    - data/omni3d/Omni3D/*_train.json
    - data/omni3d/Omni3D/*_val.json
  image_root: data/omni3d          # every image file_path is relative to this folder
  # The paper's geometric + metadata thresholds (App. "Annotation Filtering").
  min_footprint_px: 32.0           # 2D footprint (tight, else trunc, else proj) >= 32 x 32 px
  max_truncation: 0.05             # truncation <= 0.05
  min_visibility: 0.8              # visibility >= 0.8 ...
  min_visibility_nuscenes: 0.6     # ... relaxed to >= 0.6 for nuScenes (coarse visibility bins)
  nuscenes_names: [nuscenes]       # dataset info.name substrings (case-insensitive) that mean nuScenes
  min_iou_tight_proj: 0.85         # IoU(bbox2D_tight, bbox2D_proj) > 0.85 when both are set
  max_geom_truncation: 0.05        # 1 - area(trunc) / area(proj) <= 0.05
  unknown_passes: true             # truncation/visibility < 0 = unknown -> passes (Omni3D convention)

perturb:
  seed: 0                          # per-annotation RNG = (seed, ann_id)
  crop_size: 336                   # square crop side, pixels
  crop_margin: 1.5                 # crop side = 1.5 x the longer side of bbox2D_tight (else proj)
  jpeg_quality: 95                 # stored crops (and rendered samples)
  min_wireframe_px: 8.0            # perturbed wireframe smaller than this in the crop -> re-draw
  max_attempts: 20                 # draws per slot before the sample is a reject
  shard_size: 256                  # annotations per shard (unit of fan-out and resume)
  workers: 2                       # processes of the DVC stage (Prefect fans out on its own runner)
  render_samples: false            # also store each rendered sample as JPEG (consumers can re-render)
  contact_sheet_objects: 4         # rows of plots/perturb_examples.png

semantic_filter:
  # Judge backend (paper App. "VLM-based semantic filter"): heuristic = the offline deterministic
  # STAND-IN (HeuristicJudge, recorded as "heuristic-standin"; cannot recognise categories);
  # openai = an OpenAI-compatible server (vLLM / SGLang serving the paper's Qwen3-VL-30B-A3B-Instruct);
  # transformers = a local checkpoint folder (needs the pinned transformers + torchvision).
  backend: heuristic
  base_url: http://127.0.0.1:8000/v1     # openai: API root (before /chat/completions)
  model: Qwen/Qwen3-VL-30B-A3B-Instruct  # openai: served model name
  api_key_env: REFINEANY3D_API_KEY       # openai: env var with the key (fallback OPENAI_API_KEY); never written
  structured_output: json_schema         # json_schema | vllm_structured_outputs | guided_json | none
  checkpoint: ""                         # transformers: checkpoint folder
  device: auto                           # transformers: auto | cpu | cuda[:N]
  dtype: auto                            # transformers: auto | bfloat16 | float16 | float32
  concurrency: 8                         # openai: requests in flight; transformers: crops per batch
  timeout_s: 120.0                       # openai: per-request timeout
  max_retries: 4                         # openai: retries after timeouts / connection errors / 429 / 5xx
  backoff_s: 1.0                         # openai: first retry delay, doubled per retry (capped 60 s)
  malformed_retries: 2                   # re-asks of an answer that fails the schema, then a reject
  max_tokens: 300                        # generation budget per answer
  temperature: 0.0                       # openai: 0 = greedy
  cache_dir: data/cache/semantic_filter  # answer cache (responses.jsonl); not a DVC out, survives reruns
  chunk_size: 64                         # crops built and judged per chunk
  examples: 8                            # crops on plots/semantic_examples.png

cot:
  # Chain-of-thought targets (paper App. "Chain-of-Thought Reasoning Targets"): template = the offline
  # STAND-INS (TemplateCaptioner "template-standin-captioner" + TemplateComposer "template-standin",
  # recorded as such in every row and metrics file); openai = two OpenAI-compatible servers (a VLM
  # captioner that sees the crop, a text LLM composer). Answers are cached in data/cache/cot.
  backend: template
  seed: 0                          # per-sample RNG from (seed, sample_id): framing, recall skip, phrasing
  framing_weights:                 # evidence framing drawn per sample (must sum to 1)
    size: 0.4
    enclosure: 0.4
    mixed: 0.2
  recall_skip: 0.3                 # share of samples without the world-knowledge Recall step
  max_attempts: 3                  # compositions (and captions) per sample before an invalid one is a reject
  concurrency: 8                   # openai: requests in flight (threads)
  workers: 2                       # template: processes (output does not depend on it)
  captioner:                       # openai: the VLM (paper: Qwen3-VL-235B-A22B-Instruct)
    base_url: http://127.0.0.1:8000/v1
    model: Qwen/Qwen3-VL-235B-A22B-Instruct
    api_key_env: REFINEANY3D_API_KEY   # env var holding the key; never written anywhere
    timeout_s: 120.0
    max_retries: 4                 # after timeouts / connection errors / 408/409/425/429/5xx
    backoff_s: 1.0                 # first retry delay, doubled per retry (capped 60 s)
    temperature: 0.2
    max_tokens: 80
  composer:                        # openai: the text LLM (paper: Qwen3-235B-A22B-Instruct-2507)
    base_url: http://127.0.0.1:8000/v1
    model: Qwen/Qwen3-235B-A22B-Instruct-2507
    api_key_env: REFINEANY3D_API_KEY
    timeout_s: 120.0
    max_retries: 4
    backoff_s: 1.0
    temperature: 0.7
    max_tokens: 400

decision:
  # The small CNN decision model (stage train_decision): the paper's lightweight discriminative
  # action classifier, the CPU STAND-IN for the VLM. Same rendered samples, same two tokens.
  input_size: 128                  # the 336 px render is downscaled (INTER_AREA) to this; the VLM sees 336
  width: [32, 48, 96]              # channels: stem, then two stride-2 stages (final map input_size / 16)
  patch: 4                         # stem: 4x4 stride-4 patchify conv (2 = 3x3 stride-2, needs 4 widths)
  coords: true                     # CoordConv: x, y coordinate input channels
  global_pool: true                # global max + mean of the last map beside the flattened map
  context: false                   # camera-aware inputs: ray channels, angular size, log(d / s_obj) (train_camaware)
  hidden: 128                      # shared fully connected layer before the direction / magnitude heads
  epochs: 5
  lr: 0.001                        # AdamW peak; 5% linear warm-up, cosine decay
  weight_decay: 0.0001
  batch_size: 64
  label_smoothing: 0.05
  magnitude_weight: 1.0            # magnitude loss (non-ok targets only) vs direction loss
  ratio_weight: 1.0                # auxiliary smooth-L1 regression of r (training-only head)
  calibrate: true                  # fold logit biases fitted on the validation split into the heads
  seed: 0
  val_fraction: 0.1                # share of annotations held out (all 9 slots of an object together)
  splits: [train]                  # samples.parquet splits used; not val: it holds novel categories
  max_samples: 0                   # cap on training samples (seeded subset); 0 = all
  threads: 2                       # torch intra-op threads
  workers: 1                       # DataLoader processes decoding + rendering samples
  augment:
    resample_r: true               # fresh r in the sample's slot at every render (same target)
    hflip: true                    # mirror the rendered sample
    color_jitter: 0.2              # saturation / contrast / brightness x U(0.8, 1.2)
    crop_jitter: 0.0               # zoom / shift the fixed crop by up to this before drawing (0.04 cost ~9 DirAcc)
    blur_prob: 0.2                 # down-and-up resample of the crop (small objects)
    noise_sd: 0.0                  # sensor noise sd U(0, x) * 255 before the wireframe (sim-to-real; train_real variants)
    jpeg_prob: 0.0                 # JPEG round trip at quality U(20, 80) before the wireframe (sim-to-real)

export:
  opset: 18
  parity_atol: 0.0001              # max |logit(torch) - logit(onnx)| allowed; beyond it the stage fails
  parity_samples: 64               # rendered validation samples of the parity check
  int8: true                       # also write models/decision.int8.onnx (dynamic quantisation)
  eval_samples: 900                # validation samples comparing float vs int8 accuracy (0 = all)
  threads: 2

refine:
  # Stage refine (refineany3d.refine.files) -> data/refined/{detections,autolabels,kitti}/, metrics/refine.json;
  # the auto-labels are refined with autolabel.refine_backend.
  model: gainhead:models/gain_head/plans_seed0.json   # the detector's test predictions: the best-val closed-set refiner
  kitti_backends:                  # real KITTI LiDAR boxes (already accurate): share of first-call <depth_ok> = do no harm
    - gainhead:models/gain_head/plans_seed0.json   # refine.model
    - gainhead:models/gain_head/seed0.json
    - models/decision.onnx
    - models/decision_cam.onnx
  t_max: 2                         # decide calls per object at most (the paper's T_max)
  threads: 2
  chunk: 256                       # objects refined together (one batched decide per step)

refine3d:
  # The Refine3D benchmark (evaluate stage): every backend on every split; GT boxes of each split's
  # datasets perturbed with the training protocol (9 slots per annotation, filter as in training).
  splits:
    standard:                      # in-distribution: the test files, base categories only
      - {dataset: data/omni3d/Omni3D/SynthStreet_test.json, image_root: data/omni3d, exclude_categories: [novel]}
      - {dataset: data/omni3d/Omni3D/SynthRoom_test.json, image_root: data/omni3d, exclude_categories: [novel]}
      - {dataset: data/omni3d/Omni3D/SynthTabletop_test.json, image_root: data/omni3d, exclude_categories: [novel]}
    novel_category:                # categories never trained on (OVMono3D-style *_test_novel files)
      - {dataset: data/omni3d/Omni3D/SynthStreet_test_novel.json, image_root: data/omni3d}
      - {dataset: data/omni3d/Omni3D/SynthRoom_test_novel.json, image_root: data/omni3d}
      - {dataset: data/omni3d/Omni3D/SynthTabletop_test_novel.json, image_root: data/omni3d}
    novel_camera:                  # test scenes re-rendered with K_s = diag(s, s, 1) K, s = 0.5 / 0.75 / 1.5
      - {dataset: data/omni3d/Omni3D/SynthStreet_test_cam0.5.json, image_root: data/omni3d, exclude_categories: [novel]}
      - {dataset: data/omni3d/Omni3D/SynthStreet_test_cam0.75.json, image_root: data/omni3d, exclude_categories: [novel]}
      - {dataset: data/omni3d/Omni3D/SynthStreet_test_cam1.5.json, image_root: data/omni3d, exclude_categories: [novel]}
      - {dataset: data/omni3d/Omni3D/SynthRoom_test_cam0.5.json, image_root: data/omni3d, exclude_categories: [novel]}
      - {dataset: data/omni3d/Omni3D/SynthRoom_test_cam0.75.json, image_root: data/omni3d, exclude_categories: [novel]}
      - {dataset: data/omni3d/Omni3D/SynthRoom_test_cam1.5.json, image_root: data/omni3d, exclude_categories: [novel]}
      - {dataset: data/omni3d/Omni3D/SynthTabletop_test_cam0.5.json, image_root: data/omni3d, exclude_categories: [novel]}
      - {dataset: data/omni3d/Omni3D/SynthTabletop_test_cam0.75.json, image_root: data/omni3d, exclude_categories: [novel]}
      - {dataset: data/omni3d/Omni3D/SynthTabletop_test_cam1.5.json, image_root: data/omni3d, exclude_categories: [novel]}
    kitti_real:                    # real KITTI frames, perturbed GT: sim-to-real transfer
      - {dataset: data/kitti/kitti_pr653.json, image_root: ../shared/data/real/kitti_openpcdet_pr653/data/kitti}
      - {dataset: data/kitti/kitti_mmdet3d.json, image_root: ../shared/data/real/kitti_reconstructed_from_mmdet3d}
      - {dataset: data/kitti/kitti_tiny101_test.json, image_root: ../shared/data/real/kitti_tiny101}   # frames 000035-000049 only
  backends:                        # in table order; the CNN ones are the stand-in for the VLM
    - models/decision.onnx
    - models/decision.int8.onnx
    - models/decision
    - models/decision_cam.onnx     # camera-aware twin (stage train_camaware): + ray channels, angular size
    - models/decision_coupled.onnx # the coupled-target twin (stage train_coupled); its row: decision-cnn-onnx:decision_coupled
    - gated:models/decision.onnx   # the CNNs behind their val-calibrated gates (stage calibrate_gate)
    - gated:models/decision_coupled.onnx
    - geometric
    - always-ok
    - random
    - fusion:models/fusion.json    # the non-visual scene backends (stages calibrate_fusion, train_regressor, train_gain_head),
    - regressor:models/scene_regressor.json   # scored in scene rounds: every object of an image perturbed at once
    - gainhead:models/gain_head/seed0.json
    - gainhead:models/gain_head/plans_seed0.json   # the plan head (gain_head.plans), row gain-head-plans
    - vlm-nocot:models/refiner     # the VLM path (tiny random-init Qwen3-VL on CPU), Action tokens without the CoT
  cot_backends:                    # stage evaluate_refine3d_cot -> metrics/refine3d_cot.json (not trained by `make demo`)
    - vlm:models/refiner_cot       # the recipe's CoT twin (stages train_stage2_cot, export_vlm_cot): CoT, then the Action tokens
  optional: [models/decision.int8.onnx, vlm-nocot:models/refiner]   # skipped (and reported) when absent
  backend_max_objects:             # slow backends: at most this many objects per split (seeded; all 9 slots each)
    vlm-nocot:models/refiner: 48
    vlm:models/refiner_cot: 24
  seed: 0                          # perturbation ratios (per annotation) and the random backend
  t_max: 2
  max_objects: 0                   # annotations per split at most (seeded subset); 0 = all
  threads: 2
  scene_score: 0.5                 # detector score of every perturbed box in scene rounds (Refine3D has no detector)

vlm:
  # The RefineAny3D VLM (stages train_stage1, train_stage2, export_vlm; refineany3d.vlm). "tiny" builds a
  # ~1 M-parameter random Qwen3-VL (results labelled "tiny random-init Qwen3-VL trained on CPU — not the
  # paper's model"); a local Qwen3-VL-8B-Instruct folder gives the paper's recipe (docs/scaling.md).
  model: tiny
  tiny:                            # sizes of the tiny model (only when model: tiny)
    vocab_size: 2000               # BPE target of the locally trained Qwen2-style tokenizer
    reserved_rows: 64              # spare embedding rows (the action tokens land there, no resize)
    pad_vocab_to: 64
    hidden_size: 128
    intermediate_size: 256
    num_layers: 2
    num_heads: 4
    num_kv_heads: 2
    vision_depth: 2
    vision_hidden_size: 64
    vision_intermediate_size: 128
    vision_num_heads: 4
    tie_embeddings: false
  token_scheme: factored           # factored (paper: 3 dir + 3 mag) | joint (7 tokens) | plain (text)
  token_init: semantic             # semantic (paper: mean of the phrase's sub-tokens) | random | anchor
  anchor_word: depth               # anchor init copies this word's embedding into every token
  use_cot: true                    # train on CoT + Action line; false = the "No CoT" ablation
  infer_use_cot: true              # refine with the CoT; false prefills "Action: " (skips it)
  max_cot_tokens: 160              # free-text budget; the direction token is forced after it
  max_pixels: 102400               # 320 x 320: the 336 render is resized to 320 explicitly (no silent resize)
  batch_size: 8                    # micro-batch per process
  grad_accum: 1
  seed: 0
  gradient_checkpointing: false
  dtype: auto                      # auto = bf16 autocast on CUDA, fp32 on CPU
  attn_implementation: auto        # auto = flash_attention_2 on CUDA when installed, else sdpa
  checkpoint_every: 0              # resumable state every N optimiser steps (0 = none)
  decode_batch_size: 16
  eval_max_samples: 64             # val samples for DirAcc / FullAcc with and without CoT (0 = all)
  data_workers: 0                  # DataLoader processes rendering + encoding samples (0 = in process)
  cpu_threads: 2                   # torch threads on CPU: the 2 cores the stages run on one at a time (0 = torch default)
  export_dtype: auto               # auto = bf16 for a real checkpoint, fp32 for the tiny one
  stage1:                          # paper: AdamW 5e-3, cosine, 5% warm-up, 1 epoch, stratified subsample
    lr: 0.005
    warmup: 0.05
    epochs: 1.0
    subsample: 0.1
    weight_decay: 0.0
    grad_clip: 0.0
    max_steps: 0
    skip: false                    # the "No Stage 1" ablation
  stage2:                          # paper: AdamW 1e-5, cosine, 3% warm-up, clip 1.0, 1 epoch, vision frozen
    lr: 1.0e-05
    warmup: 0.03
    epochs: 1.0
    subsample: 1.0
    weight_decay: 0.0
    grad_clip: 1.0
    unfreeze_vision: false         # the "No freeze vision" ablation
    max_steps: 0
    cot_share: 1.0                 # share of samples trained on their CoT (the rest: the bare Action line)
  recipe: auto                     # auto = from_scratch for the tiny model, paper for a checkpoint | paper | from_scratch
  from_scratch:                    # a random-init model's recipe (docs/scaling.md "can it see"): replaces stage1 / stage2 / max_pixels
    max_pixels: 16384              # 128 x 128: 16 merged visual tokens
    stage1:                        # a short warm-up of the token rows
      lr: 0.005
      warmup: 0.05
      epochs: 1.0
      subsample: 0.1
      weight_decay: 0.0
      grad_clip: 0.0
      max_steps: 20
      skip: false
    stage2:                        # lr 1e-4, vision tower trained: seed-robust (3e-4 spread the seeds by 12 points; docs/scaling.md)
      lr: 0.0001
      warmup: 0.05
      epochs: 2.0                  # ~22 min on 2 cores at full size (17,304 samples)
      subsample: 1.0
      weight_decay: 0.0
      grad_clip: 1.0
      unfreeze_vision: true
      max_steps: 0
      cot_share: 0.0               # the bare Action line only: with the CoT (1.0 and 0.5) it stays at chance (docs/scaling.md)

vlm_ablation:
  # The paper's ablation table at tiny scale (stage evaluate_vlm_ablation; refineany3d.experiments.vlm_ablation):
  # each row changes one choice of the vlm recipe above and trains on this fixed budget, once per seed.
  rows: [default, plain_text, joint_tokens, init_random, init_anchor, no_stage1, with_cot, vision_frozen]   # no_cot for a recipe that trains on the CoT
  seeds: [0, 1]
  stage1_steps: 20
  stage2_steps: 1200               # x batch 8 = 9,600 samples per row: above the onset (600 steps stayed at chance)
  eval_samples: 64                 # the same stratified val samples for every row
  stage2_lr: 0.0003                # the short budget's lr (at 1,200 steps the recipe's 1e-4 left seed 1 below the onset)

flows:
  # Prefect orchestration (flows/pipeline.py, docs/orchestration.md); no DVC stage reads this
  # section. `dvc repro` runs the same stage functions without Prefect.
  runner: threads                  # shard fan-out of semantic_filter / perturb / cot: threads | dask (prefect-dask)
  dask_address: ""                 # dask: a running scheduler, e.g. tcp://10.0.0.5:8786; "" = a LocalCluster
  dask_workers: 2                  # LocalCluster worker processes (threads runner: pool size)
  semantic_shards: 4               # semantic_filter shards (by image)
  cot_shards: 4                    # cot shards (by annotation)
  remote_retries: 3                # retries of the remote-model tasks (semantic filter, CoT, VLM refinement), transient errors only
  remote_retry_delays_s: [10.0, 60.0, 300.0]   # before retry 1, 2, 3 (the last repeats)
  stage_retries: 0                 # local stages: a deterministic failure fails again
  flow_retries: 0                  # whole-flow retries; stages done earlier in the same run come from the per-run cache

autolabel_job:
  # The scheduled auto-labeling job (flows/autolabel.py): inbox images (+ <stem>.json sidecar with K
  # and 2D boxes, or upstream predictions) -> auto-label -> refine -> outbox; ledger = SQLite (WAL).
  inbox: runs/autolabel/inbox
  outbox: runs/autolabel/outbox      # <stem>-<hash12>.json: refined Omni3D results per image
  ledger: runs/autolabel/ledger.sqlite
  work_dir: runs/autolabel/work
  backend: models/decision.onnx      # refinement backend (make_decider spec), e.g. vllm:http://127.0.0.1:8000/v1
  t_max: 2
  threads: 2
  priors_from: [data/omni3d/Omni3D/*_train.json]   # size priors of the lift (or autolabel.priors_file)
  cron: "0 * * * *"                  # the deployment's schedule (every hour, minute 0)
  timezone: UTC
  lease_s: 3600.0                    # a claim this old is taken over even if its owner cannot be checked
  max_attempts: 3                    # failures before an image stays `failed` (listed by --status)
  retries: 2                         # Prefect retries of one image on transient errors (remote backend)
  retry_delay_s: 30.0
  max_items: 0                       # images per run at most; 0 = all new ones

detector:
  # The small monocular 3D detector (stages detect, retrain; refineany3d.detector): a CNN on the 2D
  # box crop + focal-normalised box geometry + a category embedding -> log-depth, log-dims (vs the
  # category's median), allocentric yaw + tilt, projected-centre offset (the 3D centre is
  # back-projected with the image's own K). The upstream detector whose boxes get refined.
  train: [data/omni3d/Omni3D/*_train.json]   # labelled dataset JSONs (retrain swaps in auto-labels)
  val: [data/omni3d/Omni3D/*_val.json]       # GT, scored per epoch (reported only: the LAST epoch is kept)
  predict: [data/omni3d/Omni3D/*_val.json, data/omni3d/Omni3D/*_test.json]   # one results JSON per file
  image_root: data/omni3d
  boxes2d: gt                      # gt = each annotation's own 2D box (the paper's "w/ GT 2D box") | path of 2D detections (results JSON)
  box2d_field: tight               # tight (visible pixels; unset = not visible -> no box) | trunc | proj
  crop_size: 48                    # CNN input side (multiple of 16)
  crop_margin: 1.3                 # crop side = margin x the 2D box's longer side
  width: [16, 32, 64, 96]          # channels: stem, three stride-2 stages
  embed_dim: 16                    # category embedding (+ an 'unknown' row)
  hidden: 192
  epochs: 10
  lr: 0.003                        # AdamW peak; 5% warm-up, cosine decay
  weight_decay: 0.0001
  batch_size: 128
  box_jitter: 0.05                 # training 2D boxes shifted by U(-a, a) x size, scaled by exp(U(-a, a))
  max_truncation: 0.5              # training labels more truncated than this are left out (counted)
  min_box_px: 4.0                  # smaller 2D boxes get no prediction (counted)
  max_train_objects: 0             # seeded cap; 0 = all
  seed: 0
  threads: 2

autolabel:
  # The auto-labeler (stage autolabel; refineany3d.autolabel): LabelAny3D / OVMono3D-GEO-style lifting
  # of each GT 2D box with a depth map: surface depth (a low percentile of the box's central region)
  # + the surface-to-centre offset of the category's prior size and the fitted orientation (support
  # plane by RANSAC on the depth map, allocentric yaw by 2D-envelope IoU). Depth format: docs/custom_data.md.
  inputs: [data/omni3d/Omni3D/*_train.json, data/omni3d/Omni3D/*_val.json, data/omni3d/Omni3D/*_test.json]
  image_root: data/omni3d
  priors_from: [data/omni3d/Omni3D/*_train.json]   # per-category median dims = the size priors (a stand-in for world-knowledge priors)
  priors_file: ""                  # optional JSON {category: [w, h, l]} instead
  depth_source: synthetic_degraded # synthetic_degraded (the exact synthetic map, degraded below) | files (a depth model's output)
  depth_dir: ""                    # files: folder of <image stem>.png (uint16) / .npy (float metres); "" = each image's depth_path
  depth_png_scale: 256.0           # PNG value per metre
  box2d_field: tight               # which GT 2D box is lifted
  inner_fraction: 0.5              # central region (fraction of width and height) the surface depth is read in
  surface_percentile: 30.0         # low percentile: the object, not the background behind it
  dims: prior                      # prior | fit (prior scaled so the projected cuboid matches the 2D box)
  yaw: fit                         # fit (allocentric yaw by 2D IoU, mod pi) | zero
  yaw_steps: 24
  refine_backend: fusion:models/fusion_autolabel.json   # refines the training auto-labels (retrain stage): scene fusion calibrated on the val auto-labels
  retrain_seeds: [0, 1, 2]         # detector seeds of the retrain stage (both detectors per seed)
  degrade:                         # the synthetic depth made to look like a monocular depth foundation model's
    scale_sigma: 0.10              # per-image global scale x exp(N(0, sigma))
    far_bias: 0.04                 # x (1 + far_bias log(d / ref_depth)): range-dependent bias
    ref_depth: 5.0
    edge_blur_px: 7                # box filter across depth discontinuities (flying pixels at object edges)
    edge_threshold: 0.05           # relative depth jump that marks an edge
    noise_rel: 0.02                # spatially correlated multiplicative noise ...
    noise_px: 5                    # ... over this many pixels
    seed: 0                        # per-image RNG = (seed, image id)

experiments:
  # The downstream experiments of the evaluate stage (refineany3d.experiments): closed_set (a),
  # autolabel (b), convergence (c), oracle (d) -> metrics/{closed_set,autolabel,convergence,oracle}.json.
  test: [data/omni3d/Omni3D/*_test.json]   # GT test files, one per sub-dataset (Omni3D AP3D pooled over them)
  image_root: data/omni3d
  backends:                        # closed-set refiners, in table order
    - gainhead:models/gain_head/plans_seed0.json   # the gain head that also scores the scene plans (gain_head.plans); 3 seeds
    - gainhead:models/gain_head/plans_seed1.json   #   (first: the best val AP3D of all refiners, metrics/gain_head.json)
    - gainhead:models/gain_head/plans_seed2.json
    - gainhead:models/gain_head_cf1/plans_seed0.json   # ... on the 2nd cross-fitting
    - gainhead:models/gain_head_cf1/plans_seed1.json
    - gainhead:models/gain_head_cf1/plans_seed2.json
    - gainhead:models/gain_head/seed0.json    # per-action IoU-gain head (stage train_gain_head), non-visual, the paper's steps; 3 seeds
    - gainhead:models/gain_head/seed1.json
    - gainhead:models/gain_head/seed2.json
    - gainhead:models/gain_head_cf1/seed0.json   # the 3 seeds on the 2nd cross-fitting (crossfit_seed1)
    - gainhead:models/gain_head_cf1/seed1.json
    - gainhead:models/gain_head_cf1/seed2.json
    - fusion:models/fusion.json    # scene fusion: detector depth x ground plane (stage calibrate_fusion), non-visual
    - regressor:models/scene_regressor.json   # scene regressor on cross-fitted detector boxes (stage train_regressor), non-visual
    - models/decision.onnx         # CNN decision model trained on depth-only perturbations (stand-in for the VLM)
    - models/decision_cam.onnx     # its camera-aware twin (stage train_camaware): same samples, + camera inputs
    - models/decision_coupled.onnx # the same model trained on coupled perturbations (stage train_coupled)
    - gated:models/decision.onnx   # ... behind the abstention gate calibrated on val (stage calibrate_gate)
    - gated:models/decision_coupled.onnx
    - geometric                    # geometric projection fitting (paper App. A.1)
    - vlm-nocot:models/refiner     # the VLM (tiny random-init Qwen3-VL on CPU), without CoT for speed
  optional: [vlm-nocot:models/refiner]   # skipped (and reported) when absent
  convergence_backends:           # the forced-K sweep and the exits per call of: the lead (the plan head), the
    - gainhead:models/gain_head/plans_seed0.json   # steps-only gain head, the scene fusion, the CNN with and
    - gainhead:models/gain_head/seed0.json         # without coupled training (seed 0 of each head)
    - fusion:models/fusion.json
    - models/decision.onnx
    - models/decision_coupled.onnx
  convergence_k: [0, 1, 2, 3, 4]
  t_max: 2
  kitti_dataset: SynthStreet       # also scored with KITTI R40 (strict and loose overlaps)
  groups:                          # pooled summary rows, as Omni3D's In / Out
    Omni3D_Out: [SynthStreet]
    Omni3D_In: [SynthRoom, SynthTabletop]
  oracle_match_iou: 0.5            # predictions without ann_id: greedy 3D-IoU matching (paper App. Oracle Study)
  gate_models: [models/decision.onnx, models/decision_coupled.onnx]   # abstention gates calibrated on val (stage calibrate_gate)
  gallery: 8                       # before/after crops in plots/gallery
  gallery_backend: models/decision.onnx
  threads: 2
  chunk: 256                       # objects refined together

scene:
  # The scene-fusion refiner (stages calibrate_fusion, ceilings; refineany3d.refine.scene / fusion):
  # per image, the ground plane fitted from the detector's own boxes (leave-one-out) gives each box a
  # size-independent second depth; fused with the detector's by inverse variance. Priors (camera
  # height / pitch / roll) are fitted on the train split's GT; sds, biases, shrink and margin on val.
  priors:                          # fixed priors of datasets without training images (by info.name)
    KITTI: {height: 1.65, height_sd: 0.1, pitch: 0.0, pitch_sd: 0.02, roll_sd: 0.01}
  default: ""                      # calibration for an unknown dataset ("" = never move there)
  shrinks: [0.5, 0.75, 1.0]        # share of the fused move made (chosen per dataset on val AP3D)
  margins: [0.0, 0.01, 0.02, 0.04] # minimum |log d_f / d| for a move (chosen per dataset on val AP3D)
  n_boot: 500                      # paired image-bootstrap replicates (val check, closed-set CIs)
  seed: 0
  crossfit_folds: 4                # stage crossfit: K detectors, each predicts the train fold it never saw
  crossfit_seed: 0
  ridges: [1.0, 10.0, 100.0, 1000.0]   # stage train_regressor: ridge strengths (chosen per dataset by val MSE)

gain_head:
  # The per-action IoU-gain head (stage train_gain_head; refineany3d.refine.gainhead): per sub-dataset
  # an MLP from the scene regressor's features to each action's change of 3D IoU with GT, trained on
  # the cross-fitted detector boxes and their action-moved copies; the margin chosen on val.
  hidden: [64, 64]                 # hidden layer widths
  epochs: 30                       # passes over the training states (one-cycle schedule)
  lr: 0.003                        # peak AdamW learning rate
  weight_decay: 0.0001
  batch: 512                       # states per step
  margins: [0.0, 0.01, 0.02, 0.04, 0.06, 0.08]   # min predicted IoU gain of the best move (per dataset, on val AP3D)
  seeds: [0, 1, 2]                 # one model per seed, each scored in the closed set
  min_train_objects: 50            # fewer matched train boxes in a sub-dataset: no head there (never moves)
  min_val_objects: 10              # fewer matched val boxes: likewise
  plans: [fused, row, center]      # also train plans_seed<s>.json: the head that scores these scene plans beside the 6
                                   #   moves (val AP3D 45.03 vs 44.51 over 2 x 3 models; docs/refinement.md); [] = steps only

visual_head:
  # The visual IoU-gain head (stage train_visual_head; refineany3d.refine.visualhead): gain_head's scene
  # features + the decision CNN's action probabilities on the rendered crop, trained on the cross-fitted
  # detector boxes AND the train split's perturbed-GT slot samples; MLP and closed-set margins as gain_head.
  cnn: models/decision_cam.onnx    # whose probabilities on the crop are inputs (the stand-in for the VLM)
  slot_max_objects: 1000           # annotations per train file whose 9 slot samples join the training states
  val_slot_max_objects: 300        # annotations per val file: choose the margin of boxes without a detector score
  slot_seed: 0                     # the slot samples' draw and subset (train / val files only)
  margins_no_score: [0.0, 0.01, 0.02, 0.04, 0.06, 0.08]   # per dataset, on val slot DirAcc
  seeds: [0, 1, 2]                 # one model per seed, each scored in the closed set
  plans: [fused, row, center]      # also train plans_seed<s>.json: the visual head that scores these scene plans beside
                                   #   the 6 moves (backend gain-head-visual-plans); [] = steps only

coupled:
  # The decision model on COUPLED perturbations (stage train_coupled): each perturbation sample also
  # takes one of the detector's val residuals (dims, yaw + tilt, projected position); target = the
  # depth correction. Training / export use the decision / export sections.
  dims: true
  yaw: true                        # yaw and tilt
  lateral: true                    # projected-centre offset at fixed depth
  strength: 1.0                    # residual scale (0 = depth-only samples)
  seed: 0
  epochs: null                     # null = decision.epochs (the same recipe)

camaware:
  # The camera-aware decision CNN (stage train_camaware -> models/decision_cam.onnx): the decision
  # recipe on the same samples with decision.context on (f-normalised ray channels from K and the crop,
  # the crop's angular size and log(d / s_obj)): the image-only model's paired twin.
  epochs: null                     # null = decision.epochs (the same recipe and budget)

detbox:
  # The decision CNN trained on the detector's own boxes (stages detbox_samples, train_detbox ->
  # models/decision_det.onnx): the camera-aware recipe with a share of every epoch drawn from the
  # cross-fitted detector boxes of the train split, each labelled with its best-IoU action.
  share: 0.5                       # share of each epoch's training rows from the detector-box samples
  label_margin: 0.01               # a move is the label only when it raises the 3D IoU by > this (a priori)
  with_moves: true                 # also each box moved by each moving action (a second call's states)
  epochs: null                     # null = decision.epochs (the camera-aware twin's budget)
  extra_seeds: [1, 2]              # further decision.seed values (stage detbox_seeds): 3 seeds with decision.seed

scenecnn:
  # The scene-aware decision CNN (stages scene_samples, train_scenecnn -> models/decision_scene.onnx):
  # the detector-box recipe with the scene fusion's opinions (models/fusion.json) as further inputs.
  share: 0.8                       # share of each epoch from the scene samples (null = detbox.share); chosen on val
  epochs: 8                        # null = the detbox recipe's; 8 chosen on val (2 configurations tried)

real_training:
  # Training on real annotations (stages filter_real -> semantic_filter_real -> perturb_real ->
  # cot_real -> train_real; docs/custom_data.md): the same curation stages as the synthetic data,
  # then a decision model trained on synthetic + real samples against its synthetic-only twin.
  sources:                         # Omni3D JSONs with their image roots (the KITTI conversion writes one)
    - {dataset: data/kitti/kitti_tiny101_train.json, image_root: ../shared/data/real/kitti_tiny101}   # frames 000000-000034
  test:                            # held-out real frames both twins are scored on (never a training frame)
    - {dataset: data/kitti/kitti_tiny101_test.json, image_root: ../shared/data/real/kitti_tiny101}    # frames 000035-000049
  real_share: 0.25                 # share of the mixed model's samples per epoch drawn from the real rows
  samples_per_epoch: 8000          # training samples per epoch of BOTH twins: the equal budget
  epochs: 2
  seeds: [0, 1]
  standard_max_objects: 200        # synthetic Standard objects the twins are also scored on (seeded)
  variants:                        # sim-to-real candidates: synthetic-only twins with decision.augment overrides
    sim2real_aug: {noise_sd: 0.03, jpeg_prob: 0.5}   # sensor noise + JPEG artefacts on the crop

heldout:
  # The held-out real check (stage evaluate_heldout): nuScenes frames never tuned on, scored once.
  nuscenes_info: ../shared/data/real/mmdetection3d/demo/data/nuscenes/n015-2018-07-24-11-22-45+0800.pkl
  backends:                        # a model path that does not exist is skipped and reported
    - models/decision.onnx
    - models/real_training/synthetic_seed0
    - models/real_training/synthetic_seed1
    - models/real_training/mixed_seed0
    - models/real_training/mixed_seed1
    - geometric
    - always-ok

report:
  title: RefineAny3D on the embedded synthetic benchmark
  max_categories: 30               # bars in the per-category AP chart
