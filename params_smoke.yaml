# The SMOKE profile: every stage of dvc.yaml (the tiny VLM included) on tiny sizes, in <= 5 min on
# 2 cores. An overlay of params.yaml: only the keys below change (nested sections merge key by key,
# lists and plain mappings replace). Run it with `make smoke` (= python -m flows.smoke: a scratch
# copy in runs/smoke, `dvc repro` there, then every metrics file must exist and parse); see
# docs/orchestration.md. Its numbers are a pipeline check, not results.

data:
  preset: tiny                     # 160 x 120 images
  images: 20                       # scenes per sub-dataset (14 train / 2 val / 4 test, + 2 x 3 novel-camera)

filter:
  min_footprint_px: 8.0           # the paper's 32 px at 640 x 480, scaled to 160 x 120

viz:
  max_images: 2

perturb:
  shard_size: 64

decision:
  epochs: 1
  max_samples: 256
  input_size: 64

export:
  parity_samples: 8
  eval_samples: 32

refine3d:
  max_objects: 16
  backend_max_objects:
    vlm-nocot:models/refiner: 3
    vlm:models/refiner_cot: 2

vlm:
  batch_size: 4
  max_cot_tokens: 24
  eval_max_samples: 4
  decode_batch_size: 4
  stage1:
    max_steps: 2
  stage2:
    max_steps: 2
  from_scratch:                    # the recipe the tiny model trains with (vlm.recipe auto)
    stage1:
      max_steps: 2
    stage2:
      max_steps: 2

detector:
  epochs: 1
  max_train_objects: 256

experiments:
  convergence_k: [0, 1, 2]
  gallery: 2

scene:
  n_boot: 20
  shrinks: [0.5, 1.0]
  margins: [0.0, 0.02]

autolabel:
  retrain_seeds: [0, 1]           # two seeds: the per-seed layout and gain summary run, at half the cost of three

detbox:
  extra_seeds: [1]                # one further seed: the stage's per-seed layout and summary run

scenecnn:
  epochs: null                    # the smoke decision budget (decision.epochs), not the full size's 8

gain_head:
  epochs: 3
  margins: [0.0, 0.01]

visual_head:
  slot_max_objects: 20
  val_slot_max_objects: 10
  margins_no_score: [0.0, 0.02]

vlm_ablation:
  seeds: [0]
  stage1_steps: 1
  stage2_steps: 2
  eval_samples: 4

real_training:
  samples_per_epoch: 128
  epochs: 1
  seeds: [0]
  standard_max_objects: 8

heldout:
  backends: [models/real_training/mixed_seed0, geometric]   # the smoke's train_real has seed 0 only
