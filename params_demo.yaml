# The DEMO profile (`make demo`): the smoke profile with enough real-resolution data and training
# for the method to show (measured 563, 1003, 685 and 460 s on 2 cores, DirAcc 80.0; 588 s for a fresh
# clone's `make demo`, venv install included). `make demo` runs
# only the stages its summary needs (flows.smoke --targets evaluate_refine3d evaluate_closed_set:
# the Refine3D table, the closed set and its gallery), then refines the real KITTI frames with the
# demo's decision model.
# Same rules as params_smoke.yaml (an overlay of params.yaml; this file's keys apply after the smoke
# profile's). Its numbers are a demo's, from a few hundred objects: the summary prints only what
# that size resolves.
extends: params_smoke.yaml

data:
  preset: demo                     # 640 x 480, the full-size images
  images: 160                      # scenes per sub-dataset, 70 / 10 / 20 % train / val / test (100: DirAcc 79.4)

filter:
  min_footprint_px: 32.0           # the paper's threshold at 640 x 480

decision:
  epochs: 6
  max_samples: 3000                # all the demo has: about 2,800 train samples
  input_size: 64

coupled:
  epochs: 1                        # a comparison row only; the demo's model is the depth-only one

camaware:
  epochs: 1                        # likewise (stage train_camaware): the full run compares it at the same budget

gain_head:
  seeds: [0]                       # one seed (the full run scores three)
  plans: []                        # the paper-step head only (the full run also trains the one that scores scene plans)

refine:
  model: gainhead:models/gain_head/seed0.json   # the demo's gain head (it trains no plan head)

experiments:
  gallery: 8                       # before / after pictures of the closed set
  gate_models: [models/decision.onnx]   # the gate of the demo's model only (the full run adds the coupled one's)
  backends:                        # the refiners the demo shows (the full run adds seeds, the coupled model, the VLM)
    - gainhead:models/gain_head/seed0.json
    - fusion:models/fusion.json
    - models/decision.onnx
    - gated:models/decision.onnx
    - geometric
  optional: []
  convergence_backends:            # (the demo runs no convergence sweep; if run, no plan head: it trains none)
    - gainhead:models/gain_head/seed0.json
    - fusion:models/fusion.json
    - models/decision.onnx

refine3d:
  backends:                        # the demo's Refine3D table: the CNN, its geometric and trivial baselines, the tiny VLM
    - models/decision.onnx         # (the full run adds the int8 and torch copies of the CNN and the random baseline)
    - geometric
    - always-ok
    - vlm-nocot:models/refiner

# Not params: the deps / outs of stages that the params above never make them read or write (flows.smoke
# drops them from the scratch's dvc.yaml), so `make demo` does not train the comparison models it does
# not show: the coupled and camera-aware CNNs, the scene regressor, the second cross-fitting and its
# gain head (about 75 s of the demo's pipeline).
unused:
  calibrate_gate: [models/decision_coupled.onnx, models/decision_coupled.onnx.gate.json]
  evaluate_closed_set:
    - models/decision_cam.onnx
    - models/decision_coupled.onnx
    - models/decision_coupled.onnx.gate.json
    - models/scene_regressor.json
    - models/gain_head_cf1
  evaluate_refine3d:
    - models/decision_cam.onnx
    - models/decision_coupled.onnx
    - models/decision_coupled.onnx.gate.json
    - models/scene_regressor.json
