# The README's two commands: `make demo` and `make test`. Both bootstrap .venv when missing.
# torch is pinned to the build on local disk (pyproject.toml); never install an unpinned torch.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
REAL ?= ../shared/data/real
DEMO ?= runs/demo
# The embedded synthetic dataset's preset, size, seed and workers: params.yaml section `data`.
SYNTH_ARGS = $(shell $(PY) -c 'from refineany3d.config import Params; d = Params.from_yaml("params.yaml").data; print(f"--preset {d.preset} --images {d.images} --seed {d.seed} --workers {d.workers}")')

.PHONY: demo test venv bench clean

venv: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $@

# Until the embedded pipeline lands, the demo converts the real KITTI frames to Omni3D JSON
# and draws GT (solid) and Point-GNN predictions (dashed) as wireframes.
demo: venv
	$(VENV)/bin/refineany3d synth --out $(DEMO)/omni3d $(SYNTH_ARGS)
	for name in SynthStreet SynthRoom SynthTabletop; do \
		$(VENV)/bin/refineany3d viz --dataset $(DEMO)/omni3d/Omni3D/$${name}_test.json --image-root $(DEMO)/omni3d \
			--out $(DEMO)/viz_synth --max-images 4 || exit 1; done
	@test -d $(REAL) || { echo "demo: real data folder $(REAL) not found (set REAL=...)"; exit 2; }
	$(VENV)/bin/refineany3d convert kitti $(REAL)/kitti_openpcdet_pr653/data/kitti --out $(DEMO)/kitti_pr653.json
	$(VENV)/bin/refineany3d convert kitti $(REAL)/kitti_reconstructed_from_mmdet3d --out $(DEMO)/kitti_mmdet3d.json
	$(VENV)/bin/refineany3d convert kitti-results $(REAL)/kitti_pointgnn_results/results/data \
		--dataset $(DEMO)/kitti_pr653.json --out $(DEMO)/kitti_pr653_pred.json --only-dataset-frames
	$(VENV)/bin/refineany3d convert kitti-results $(REAL)/kitti_pointgnn_results/results/data \
		--dataset $(DEMO)/kitti_mmdet3d.json --out $(DEMO)/kitti_mmdet3d_pred.json --only-dataset-frames
	$(VENV)/bin/refineany3d viz --dataset $(DEMO)/kitti_pr653.json --image-root $(REAL)/kitti_openpcdet_pr653/data/kitti \
		--pred $(DEMO)/kitti_pr653_pred.json --out $(DEMO)/viz
	$(VENV)/bin/refineany3d viz --dataset $(DEMO)/kitti_mmdet3d.json --image-root $(REAL)/kitti_reconstructed_from_mmdet3d \
		--pred $(DEMO)/kitti_mmdet3d_pred.json --out $(DEMO)/viz
	@echo "demo: wireframe pictures in $(DEMO)/viz"
	@# Headline numbers of the downstream experiments (metrics/*.json of `dvc repro`) and the report's path.
	$(VENV)/bin/refineany3d report --summary

test: venv
	$(PY) -m pytest -q

# The smoke profile (params_smoke.yaml): every dvc.yaml stage on tiny sizes, `dvc repro` in a
# scratch copy of this checkout (runs/smoke/repo), then every metrics file must exist and parse.
# A second run is a no-op unless code or params changed; SMOKE_ARGS=--fresh starts over.
.PHONY: smoke
smoke: venv
	$(PY) -m flows.smoke $(SMOKE_ARGS)

bench: venv
	$(PY) benchmarks/geometry.py
	$(PY) benchmarks/curation.py
	$(PY) benchmarks/vlm.py
	$(PY) benchmarks/gpu_vlm.py

clean:
	rm -rf $(DEMO) data plots
