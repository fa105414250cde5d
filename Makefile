# The README's two commands: `make demo` and `make test`. Both bootstrap .venv when missing.
# torch is pinned to the build on local disk (pyproject.toml); never install an unpinned torch.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
REAL ?= ../shared/data/real
DEMO ?= runs/demo

.PHONY: demo test venv bench clean repro lint

venv: $(VENV)/.installed

# pip compiles the ~21k installed .py files one by one (about 90 s here); installing with
# --no-compile and compiling them on all cores afterwards gives the same .pyc files in about half
# the time. The compile step is only a speed-up: a file it cannot compile is imported from source.
$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q --no-compile -e '.[dev]'
	$(PY) -m compileall -q -j 0 "$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" > /dev/null || true
	touch $@

# The main job on the embedded default: the DVC pipeline (synthetic data -> filter ->
# semantic filter -> perturb -> CoT -> decision model + tiny VLM -> export -> detect -> the scene
# refiners -> evaluate: the stages that the Refine3D table and the closed set need; auto-labels,
# retrain and the other experiments are left to `make smoke` / `make repro`) at the demo size of
# params_demo.yaml (the smoke profile with 640 x 480 images and a decision model trained long
# enough to work; 370 s on a fresh clone on 2 cores, venv included; target under 10 min), in a scratch copy under $(DEMO)/pipeline (your
# checkout's data/ and dvc.lock stay untouched); then the real KITTI frames' LiDAR boxes refined by the demo's decision model, with
# before / after pictures; then a short summary (Refine3D, closed set, the pictures to open).
# The full-size default is `make repro` in the checkout (params.yaml; over 4 hours on 2 CPU cores from nothing).
DEMO_REPO = $(DEMO)/pipeline/repo
demo: venv
	$(PY) -m flows.smoke --profile params_demo.yaml --dir $(DEMO)/pipeline --targets evaluate_refine3d evaluate_closed_set
	@test -d $(REAL) || { echo "demo: real data folder $(REAL) not found (set REAL=...)"; exit 2; }
	$(VENV)/bin/refineany3d convert kitti $(REAL)/kitti_openpcdet_pr653/data/kitti --out $(DEMO)/kitti_pr653.json
	$(VENV)/bin/refineany3d convert kitti-results $(REAL)/kitti_pointgnn_results/results/data \
		--dataset $(DEMO)/kitti_pr653.json --out $(DEMO)/kitti_pr653_pred.json --only-dataset-frames
	$(VENV)/bin/refineany3d refine --pred $(DEMO)/kitti_pr653_pred.json --dataset $(DEMO)/kitti_pr653.json \
		--image-root $(REAL)/kitti_openpcdet_pr653/data/kitti --model $(DEMO_REPO)/models/decision.onnx \
		--out $(DEMO)/kitti_refined.json --viz $(DEMO)/kitti_refined
	cd $(DEMO_REPO) && $(CURDIR)/$(VENV)/bin/refineany3d report --demo --extra $(CURDIR)/$(DEMO)/kitti_refined

test: venv
	$(PY) -m pytest -q

# ruff (pyproject.toml [tool.ruff]): the linter and the formatter's check; CI runs both.
lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# The full-size default: `dvc repro` in this checkout (params.yaml) with the venv first on PATH,
# so that every stage's `python -m stages.X` runs the project's own interpreter (no activation by
# hand). REPRO_ARGS=... passes arguments through (a stage name, --dry, -s STAGE).
repro: venv
	PATH="$(CURDIR)/$(VENV)/bin:$$PATH" $(VENV)/bin/dvc repro $(REPRO_ARGS)

# The smoke profile (params_smoke.yaml): every dvc.yaml stage on tiny sizes, `dvc repro` in a
# scratch copy of this checkout (runs/smoke/repo), then every metrics file must exist and parse.
# A second run is a no-op unless code or params changed; SMOKE_ARGS=--fresh starts over.
.PHONY: smoke
smoke: venv
	$(PY) -m flows.smoke $(SMOKE_ARGS)

bench: venv
	$(PY) benchmarks/geometry.py
	$(PY) benchmarks/synth.py
	$(PY) benchmarks/curation.py
	$(PY) benchmarks/bench_semantic.py
	$(PY) benchmarks/cot.py
	$(PY) benchmarks/eval.py
	$(PY) benchmarks/refine.py
	$(PY) benchmarks/vlm.py
	$(PY) benchmarks/gpu_vlm.py
	$(PY) benchmarks/pipeline.py

clean:
	rm -rf $(DEMO) data plots
