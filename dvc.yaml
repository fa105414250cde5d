# The pipeline. Each stage is `python -m stages.<name>`, a thin CLI over one library function;
# deps list the stage module and the library modules it uses, params only the keys it reads.
stages:
  data:
    cmd: python -m stages.data --params params.yaml --out data/omni3d
    deps:
      - stages/data.py
      - src/refineany3d/synth
      - src/refineany3d/geometry
      - src/refineany3d/io
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/render.py
    params:
      - data.preset
      - data.images
      - data.seed
      - data.workers
    outs:
      - data/omni3d
  convert_kitti:
    cmd: python -m stages.convert_kitti --params params.yaml --out data/kitti
    deps:
      - stages/convert_kitti.py
      - src/refineany3d/io
      - src/refineany3d/geometry
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - ../shared/data/real/kitti_openpcdet_pr653/data/kitti
      - ../shared/data/real/kitti_reconstructed_from_mmdet3d
      - ../shared/data/real/kitti_pointgnn_results/results/data
      - ../shared/data/real/kitti_tiny101
    params:
      - kitti.roots
      - kitti.partitions
      - kitti.results
      - kitti.split
      - kitti.cam_offset
    outs:
      - data/kitti
  viz_kitti:
    cmd: python -m stages.viz_kitti --params params.yaml --data data/kitti --out plots/kitti
    deps:
      - stages/viz_kitti.py
      - src/refineany3d/viz.py
      - src/refineany3d/geometry
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/__init__.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - data/kitti
    params:
      - kitti.roots
      - kitti.results
      - viz.min_score
      - viz.max_images
    outs:
      - plots/kitti
  filter:
    cmd: python -m stages.filter --params params.yaml --out data/annotations.parquet --rejects data/rejects.parquet --metrics metrics/retention_geometric.json
    deps:
      - stages/filter.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/io
      - src/refineany3d/geometry
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - data/omni3d
    params:
      - filter.inputs
      - filter.image_root
      - filter.min_footprint_px
      - filter.max_truncation
      - filter.min_visibility
      - filter.min_visibility_nuscenes
      - filter.nuscenes_names
      - filter.min_iou_tight_proj
      - filter.max_geom_truncation
      - filter.unknown_passes
    outs:
      - data/annotations.parquet
      - data/rejects.parquet
      - metrics/retention_geometric.md:
          cache: false
    metrics:
      - metrics/retention_geometric.json:
          cache: false
    plots:
      - metrics/retention_geometric.csv:
          cache: false
          x: dataset
          y: pct
  perturb:
    cmd: python -m stages.perturb --params params.yaml --input data/judged.parquet --crops data/crops --out data/samples.parquet --rejects data/rejects_perturb.parquet --metrics metrics/perturb_distribution.json --plot plots/perturb_examples.png
    deps:
      - stages/perturb.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/geometry
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/synth/presets.py
      - data/judged.parquet
    params:
      - perturb.seed
      - perturb.crop_size
      - perturb.crop_margin
      - perturb.jpeg_quality
      - perturb.min_wireframe_px
      - perturb.max_attempts
      - perturb.shard_size
      - perturb.workers
      - perturb.render_samples
      - perturb.contact_sheet_objects
    outs:
      - data/crops
      - data/samples.parquet
      - data/rejects_perturb.parquet
    metrics:
      - metrics/perturb_distribution.json:
          cache: false
    plots:
      - plots/perturb_examples.png:
          cache: false
  semantic_filter:
    cmd: python -m stages.semantic_filter --params params.yaml --annotations data/annotations.parquet --judged data/judged.parquet --rejects data/rejects_semantic.parquet --metrics metrics/retention_semantic.json --run data/semantic_run.json --examples plots/semantic_examples.png --geometric-retention metrics/retention_geometric.json
    deps:
      - stages/semantic_filter.py
      - src/refineany3d/curation/semantic.py
      - src/refineany3d/curation/judges
      - src/refineany3d/render.py
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/io/responses.py
      - data/annotations.parquet
      - data/omni3d
      - metrics/retention_geometric.json
    params:
      - semantic_filter.backend
      - semantic_filter.base_url
      - semantic_filter.model
      - semantic_filter.structured_output
      - semantic_filter.checkpoint
      - semantic_filter.dtype
      - semantic_filter.malformed_retries
      - semantic_filter.max_tokens
      - semantic_filter.temperature
      - semantic_filter.examples
    outs:
      - data/judged.parquet
      - data/rejects_semantic.parquet
      - data/semantic_run.json
      - metrics/retention_semantic.md:
          cache: false
    metrics:
      - metrics/retention_semantic.json:
          cache: false
    plots:
      - plots/semantic_examples.png:
          cache: false
  cot:
    cmd: python -m stages.cot --params params.yaml --samples data/samples.parquet --crops data/crops --out data/cot.parquet --rejects data/rejects_cot.parquet --metrics metrics/cot_stats.json --run data/cot_run.json --cache data/cache/cot
    deps:
      - stages/cot.py
      - src/refineany3d/curation/cot
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/render.py
      - src/refineany3d/geometry
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/io/responses.py
      - data/samples.parquet
      - data/crops
    params:
      - cot.backend
      - cot.seed
      - cot.framing_weights
      - cot.recall_skip
      - cot.max_attempts
      - cot.captioner.base_url
      - cot.captioner.model
      - cot.captioner.temperature
      - cot.captioner.max_tokens
      - cot.composer.base_url
      - cot.composer.model
      - cot.composer.temperature
      - cot.composer.max_tokens
    outs:
      - data/cot.parquet
      - data/rejects_cot.parquet
      - data/cot_run.json
    metrics:
      - metrics/cot_stats.json:
          cache: false
  filter_real:
    cmd: python -m stages.filter --params params.yaml --sources real_training --out data/real/annotations.parquet --rejects data/real/rejects.parquet --metrics metrics/retention_real.json
    deps:
      - stages/filter.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/io
      - src/refineany3d/geometry
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - data/kitti
      - ../shared/data/real/kitti_tiny101
    params:
      - real_training.sources
      - filter.min_footprint_px
      - filter.max_truncation
      - filter.min_visibility
      - filter.min_visibility_nuscenes
      - filter.nuscenes_names
      - filter.min_iou_tight_proj
      - filter.max_geom_truncation
      - filter.unknown_passes
    outs:
      - data/real/annotations.parquet
      - data/real/rejects.parquet
      - metrics/retention_real.md:
          cache: false
    metrics:
      - metrics/retention_real.json:
          cache: false
    plots:
      - metrics/retention_real.csv:
          cache: false
          x: dataset
          y: pct
  semantic_filter_real:
    cmd: python -m stages.semantic_filter --params params.yaml --annotations data/real/annotations.parquet --judged data/real/judged.parquet --rejects data/real/rejects_semantic.parquet --metrics metrics/retention_semantic_real.json --run data/real/semantic_run.json --examples plots/semantic_examples_real.png --geometric-retention metrics/retention_real.json
    deps:
      - stages/semantic_filter.py
      - src/refineany3d/curation/semantic.py
      - src/refineany3d/curation/judges
      - src/refineany3d/render.py
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/io/responses.py
      - data/real/annotations.parquet
      - ../shared/data/real/kitti_tiny101
      - metrics/retention_real.json
    params:
      - semantic_filter.backend
      - semantic_filter.base_url
      - semantic_filter.model
      - semantic_filter.structured_output
      - semantic_filter.checkpoint
      - semantic_filter.dtype
      - semantic_filter.malformed_retries
      - semantic_filter.max_tokens
      - semantic_filter.temperature
      - semantic_filter.examples
    outs:
      - data/real/judged.parquet
      - data/real/rejects_semantic.parquet
      - data/real/semantic_run.json
      - metrics/retention_semantic_real.md:
          cache: false
    metrics:
      - metrics/retention_semantic_real.json:
          cache: false
    plots:
      - plots/semantic_examples_real.png:
          cache: false
  perturb_real:
    cmd: python -m stages.perturb --params params.yaml --input data/real/judged.parquet --crops data/real/crops --out data/real/samples.parquet --rejects data/real/rejects_perturb.parquet --metrics metrics/perturb_distribution_real.json --plot plots/perturb_examples_real.png
    deps:
      - stages/perturb.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/geometry
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/synth/presets.py
      - data/real/judged.parquet
      - ../shared/data/real/kitti_tiny101
    params:
      - perturb.seed
      - perturb.crop_size
      - perturb.crop_margin
      - perturb.jpeg_quality
      - perturb.min_wireframe_px
      - perturb.max_attempts
      - perturb.shard_size
      - perturb.workers
      - perturb.render_samples
      - perturb.contact_sheet_objects
    outs:
      - data/real/crops
      - data/real/samples.parquet
      - data/real/rejects_perturb.parquet
    metrics:
      - metrics/perturb_distribution_real.json:
          cache: false
    plots:
      - plots/perturb_examples_real.png:
          cache: false
  cot_real:
    cmd: python -m stages.cot --params params.yaml --samples data/real/samples.parquet --crops data/real/crops --out data/real/cot.parquet --rejects data/real/rejects_cot.parquet --metrics metrics/cot_stats_real.json --run data/real/cot_run.json --cache data/real/cache/cot
    deps:
      - stages/cot.py
      - src/refineany3d/curation/cot
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/render.py
      - src/refineany3d/geometry
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/io/responses.py
      - data/real/samples.parquet
      - data/real/crops
    params:
      - cot.backend
      - cot.seed
      - cot.framing_weights
      - cot.recall_skip
      - cot.max_attempts
      - cot.captioner.base_url
      - cot.captioner.model
      - cot.captioner.temperature
      - cot.captioner.max_tokens
      - cot.composer.base_url
      - cot.composer.model
      - cot.composer.temperature
      - cot.composer.max_tokens
    outs:
      - data/real/cot.parquet
      - data/real/rejects_cot.parquet
      - data/real/cot_run.json
    metrics:
      - metrics/cot_stats_real.json:
          cache: false
  train_decision:
    cmd: python -m stages.train_decision --params params.yaml --samples data/samples.parquet --crops data/crops --out models/decision
    deps:
      - stages/train_decision.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/data.py
      - src/refineany3d/decision/train.py
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/config.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/scene.py
      - data/samples.parquet
      - data/crops
    params:
      - decision
      - perturb.crop_size
      - perturb.crop_margin
    outs:
      - models/decision
  export:
    cmd: python -m stages.export --params params.yaml --model models/decision --samples data/samples.parquet --crops data/crops --out models/decision.onnx --int8-out models/decision.int8.onnx --metrics metrics/export.json
    deps:
      - stages/export.py
      - src/refineany3d/decision/export.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/data.py
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/config.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/scene.py
      - models/decision
      - data/samples.parquet
      - data/crops
    params:
      - export
    outs:
      - models/decision.onnx
      - models/decision.int8.onnx
    metrics:
      - metrics/export.json:
          cache: false
  train_camaware:
    cmd: python -m stages.train_camaware --params params.yaml --samples data/samples.parquet --crops data/crops --model models/decision_cam --onnx models/decision_cam.onnx --metrics metrics/camaware.json --twin models/decision/run.json
    deps:
      - stages/train_camaware.py
      - src/refineany3d/experiments/camaware.py
      - src/refineany3d/decision
      - src/refineany3d/actions.py
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/provenance.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/scene.py
      - data/samples.parquet
      - data/crops
      - models/decision
    params:
      - decision
      - camaware
      - export
      - perturb.crop_size
      - perturb.crop_margin
    outs:
      - models/decision_cam
      - models/decision_cam.onnx
    metrics:
      - metrics/camaware.json:
          cache: false
  detbox_samples:
    cmd: python -m stages.detbox_samples --params params.yaml --crossfit data/crossfit --out data/detbox --metrics metrics/detbox_samples.json
    deps:
      - stages/detbox_samples.py
      - src/refineany3d/experiments/detbox.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/data.py
      - src/refineany3d/decision/export.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/train.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/camaware.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/visualhead.py
      - data/omni3d
      - data/crossfit
    params:
      - detbox.label_margin
      - detbox.with_moves
      - detector.train
      - detector.image_root
      - perturb.crop_size
      - perturb.crop_margin
      - perturb.jpeg_quality
    outs:
      - data/detbox
    metrics:
      - metrics/detbox_samples.json:
          cache: false
  train_detbox:
    cmd: python -m stages.train_detbox --params params.yaml --samples data/samples.parquet --crops data/crops --detbox data/detbox --model models/decision_det --onnx models/decision_det.onnx --metrics metrics/detbox.json
    deps:
      - stages/train_detbox.py
      - src/refineany3d/experiments/detbox.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/data.py
      - src/refineany3d/decision/export.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/train.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/camaware.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/visualhead.py
      - data/samples.parquet
      - data/crops
      - data/detbox
    params:
      - decision
      - detbox
      - export
      - perturb.crop_size
      - perturb.crop_margin
    outs:
      - models/decision_det
      - models/decision_det.onnx
    metrics:
      - metrics/detbox.json:
          cache: false
  calibrate_gate_detbox:
    cmd: python -m stages.calibrate_gate --params params.yaml --models models/decision_det.onnx --by-dataset --detections data/detections --metrics metrics/gate_detbox.json
    deps:
      - stages/calibrate_gate.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/experiments/gate.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/visualhead.py
      - data/detections
      - data/omni3d
      - models/decision_det.onnx
    params:
      - experiments.t_max
      - experiments.chunk
      - experiments.threads
      - detector.val
      - detector.image_root
      - scene.n_boot
      - scene.seed
    outs:
      - models/decision_det.onnx.gate.json
    metrics:
      - metrics/gate_detbox.json:
          cache: false
  evaluate_detbox:
    cmd: python -m stages.evaluate_detbox --params params.yaml --model models/decision_det.onnx --detections data/detections --out data/detbox_eval --metrics metrics/detbox_eval.json
    deps:
      - stages/evaluate_detbox.py
      - src/refineany3d/experiments/detbox_eval.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/experiments/refine3d.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/visualhead.py
      - models/decision_det.onnx.gate.json
      - models/decision_det.onnx
      - data/detections
      - data/omni3d
      - data/kitti
      - ../shared/data/real/kitti_openpcdet_pr653/data/kitti
      - ../shared/data/real/kitti_reconstructed_from_mmdet3d
      - ../shared/data/real/kitti_tiny101
    params:
      - experiments
      - refine3d.splits
      - refine3d.seed
      - refine3d.t_max
      - refine3d.max_objects
      - refine3d.threads
      - refine3d.scene_score
      - scene.n_boot
      - scene.seed
      - filter.min_footprint_px
      - filter.max_truncation
      - filter.min_visibility
      - filter.min_visibility_nuscenes
      - filter.nuscenes_names
      - filter.min_iou_tight_proj
      - filter.max_geom_truncation
      - filter.unknown_passes
      - perturb.crop_size
      - perturb.crop_margin
      - perturb.min_wireframe_px
      - perturb.max_attempts
    outs:
      - data/detbox_eval
    metrics:
      - metrics/detbox_eval.json:
          cache: false
  detbox_seeds:
    cmd: python -m stages.detbox_seeds --params params.yaml --samples data/samples.parquet --crops data/crops --detbox data/detbox --detections data/detections --seed0 metrics/detbox_eval.json --seed0-train metrics/detbox.json --models models/decision_det_seeds --out data/detbox_seeds --metrics metrics/detbox_seeds.json
    deps:
      - stages/detbox_seeds.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/data.py
      - src/refineany3d/decision/export.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/train.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/camaware.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/experiments/detbox.py
      - src/refineany3d/experiments/detbox_seeds.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/experiments/detbox_eval.py
      - src/refineany3d/experiments/refine3d.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/experiments/scenecnn.py
      - src/refineany3d/experiments/gate.py
      - src/refineany3d/refine/visualhead.py
      - data/samples.parquet
      - data/crops
      - data/detbox
      - data/detections
      - data/omni3d
      - metrics/detbox_eval.json
      - metrics/detbox.json
    params:
      - decision
      - detbox
      - export
      - experiments
      - perturb.crop_size
      - perturb.crop_margin
      - scene.n_boot
      - scene.seed
    outs:
      - models/decision_det_seeds
      - data/detbox_seeds
    metrics:
      - metrics/detbox_seeds.json:
          cache: false
  scene_samples:
    cmd: python -m stages.scene_samples --params params.yaml --crossfit data/crossfit --detbox data/detbox --fusion models/fusion.json --out data/scenecnn --metrics metrics/scene_samples.json
    deps:
      - stages/scene_samples.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/data.py
      - src/refineany3d/decision/export.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/decision/train.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/camaware.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/experiments/detbox.py
      - src/refineany3d/experiments/scenecnn.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/refine/visualhead.py
      - data/omni3d
      - data/crossfit
      - data/detbox
      - models/fusion.json
    params:
      - detector.train
      - detector.image_root
    outs:
      - data/scenecnn
    metrics:
      - metrics/scene_samples.json:
          cache: false
  train_scenecnn:
    cmd: python -m stages.train_scenecnn --params params.yaml --samples data/samples.parquet --crops data/crops --scene data/scenecnn --detbox data/detbox --fusion models/fusion.json --model models/decision_scene --onnx models/decision_scene.onnx --metrics metrics/scenecnn.json
    deps:
      - stages/train_scenecnn.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/data.py
      - src/refineany3d/decision/export.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/decision/train.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/camaware.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/experiments/detbox.py
      - src/refineany3d/experiments/scenecnn.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/refine/visualhead.py
      - data/samples.parquet
      - data/crops
      - data/scenecnn
      - data/detbox
      - models/fusion.json
    params:
      - decision
      - detbox
      - scenecnn
      - export
      - perturb.crop_size
      - perturb.crop_margin
    outs:
      - models/decision_scene
      - models/decision_scene.onnx
    metrics:
      - metrics/scenecnn.json:
          cache: false
  calibrate_gate_scenecnn:
    cmd: python -m stages.calibrate_gate --params params.yaml --models models/decision_scene.onnx --by-dataset --detections data/detections --metrics metrics/gate_scenecnn.json
    deps:
      - stages/calibrate_gate.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/experiments/gate.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/refine/visualhead.py
      - data/detections
      - data/omni3d
      - models/decision_scene.onnx
    params:
      - experiments.t_max
      - experiments.chunk
      - experiments.threads
      - detector.val
      - detector.image_root
      - scene.n_boot
      - scene.seed
    outs:
      - models/decision_scene.onnx.gate.json
    metrics:
      - metrics/gate_scenecnn.json:
          cache: false
  evaluate_scenecnn:
    cmd: python -m stages.evaluate_detbox --params params.yaml --model models/decision_scene.onnx --detections data/detections --out data/scenecnn_eval --metrics metrics/scenecnn_eval.json
    deps:
      - stages/evaluate_detbox.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/experiments/detbox_eval.py
      - src/refineany3d/experiments/refine3d.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/refine/visualhead.py
      - models/decision_scene.onnx.gate.json
      - models/decision_scene.onnx
      - data/detections
      - data/omni3d
      - data/kitti
      - ../shared/data/real/kitti_openpcdet_pr653/data/kitti
      - ../shared/data/real/kitti_reconstructed_from_mmdet3d
      - ../shared/data/real/kitti_tiny101
    params:
      - experiments
      - refine3d.splits
      - refine3d.seed
      - refine3d.t_max
      - refine3d.max_objects
      - refine3d.threads
      - refine3d.scene_score
      - scene.n_boot
      - scene.seed
      - filter.min_footprint_px
      - filter.max_truncation
      - filter.min_visibility
      - filter.min_visibility_nuscenes
      - filter.nuscenes_names
      - filter.min_iou_tight_proj
      - filter.max_geom_truncation
      - filter.unknown_passes
      - perturb.crop_size
      - perturb.crop_margin
      - perturb.min_wireframe_px
      - perturb.max_attempts
    outs:
      - data/scenecnn_eval
    metrics:
      - metrics/scenecnn_eval.json:
          cache: false
  scenecnn_seeds:
    cmd: python -m stages.detbox_seeds --params params.yaml --samples data/samples.parquet --crops data/crops --detbox data/detbox --scene data/scenecnn --fusion models/fusion.json --detections data/detections --seed0 metrics/scenecnn_eval.json --seed0-train metrics/scenecnn.json --models models/decision_scene_seeds --out data/scenecnn_seeds --metrics metrics/scenecnn_seeds.json
    deps:
      - stages/detbox_seeds.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/data.py
      - src/refineany3d/decision/export.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/decision/train.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/camaware.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/experiments/detbox.py
      - src/refineany3d/experiments/detbox_eval.py
      - src/refineany3d/experiments/detbox_seeds.py
      - src/refineany3d/experiments/refine3d.py
      - src/refineany3d/experiments/scenecnn.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/experiments/gate.py
      - src/refineany3d/refine/visualhead.py
      - data/samples.parquet
      - data/crops
      - data/detbox
      - data/scenecnn
      - models/fusion.json
      - data/detections
      - data/omni3d
      - metrics/scenecnn_eval.json
      - metrics/scenecnn.json
    params:
      - decision
      - detbox
      - scenecnn
      - export
      - experiments
      - perturb.crop_size
      - perturb.crop_margin
      - scene.n_boot
      - scene.seed
    outs:
      - models/decision_scene_seeds
      - data/scenecnn_seeds
    metrics:
      - metrics/scenecnn_seeds.json:
          cache: false
  scenecnn_seed_gates:
    cmd: python -m stages.seed_gates --params params.yaml --seeds metrics/scenecnn_seeds.json --seed0 metrics/scenecnn_eval.json --detections data/detections --out data/scenecnn_seed_gates --metrics metrics/scenecnn_seed_gates.json
    deps:
      - stages/seed_gates.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/data.py
      - src/refineany3d/decision/export.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/decision/train.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/camaware.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/experiments/detbox.py
      - src/refineany3d/experiments/detbox_eval.py
      - src/refineany3d/experiments/detbox_seeds.py
      - src/refineany3d/experiments/gate.py
      - src/refineany3d/experiments/refine3d.py
      - src/refineany3d/experiments/scenecnn.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/refine/visualhead.py
      - models/decision_scene_seeds
      - metrics/scenecnn_seeds.json
      - metrics/scenecnn_eval.json
      - data/detections
      - data/omni3d
    params:
      - experiments
      - detector.val
      - detector.image_root
      - decision.seed
      - scene.n_boot
      - scene.seed
    outs:
      - data/scenecnn_seed_gates
    metrics:
      - metrics/scenecnn_seed_gates.json:
          cache: false
  train_real:
    cmd: python -m stages.train_real --params params.yaml --samples data/samples.parquet --crops data/crops --real-samples data/real/samples.parquet --real-crops data/real/crops --reference models/decision.onnx --out models/real_training --metrics metrics/real_training.json
    deps:
      - stages/train_real.py
      - src/refineany3d/experiments/real_training.py
      - src/refineany3d/experiments/refine3d.py
      - src/refineany3d/decision
      - src/refineany3d/refine
      - src/refineany3d/config.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/iou.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - data/samples.parquet
      - data/crops
      - data/real/samples.parquet
      - data/real/crops
      - data/kitti
      - data/omni3d
      - models/decision.onnx
    params:
      - decision
      - perturb
      - filter
      - refine3d.splits
      - refine3d.seed
      - refine3d.t_max
      - refine3d.threads
      - real_training
    outs:
      - models/real_training
    metrics:
      - metrics/real_training.json:
          cache: false
  evaluate_real_twins:
    cmd: python -m stages.evaluate_real_twins --params params.yaml --models models/real_training --metrics metrics/real_training_synthetic.json
    deps:
      - stages/evaluate_real_twins.py
      - src/refineany3d/experiments/real_training.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/data.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/experiments/refine3d.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/iou.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/visualhead.py
      - data/omni3d
      - models/real_training
    params:
      - filter
      - perturb
      - refine3d.splits
      - refine3d.seed
      - refine3d.t_max
      - refine3d.threads
      - real_training.standard_max_objects
    metrics:
      - metrics/real_training_synthetic.json:
          cache: false
  evaluate_heldout:
    cmd: python -m stages.evaluate_heldout --params params.yaml --out data/heldout/nuscenes.json --metrics metrics/heldout.json
    deps:
      - stages/evaluate_heldout.py
      - src/refineany3d/experiments/heldout.py
      - src/refineany3d/io/mmdet3d.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/experiments/refine3d.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/iou.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/visualhead.py
      - ../shared/data/real/mmdetection3d/demo/data/nuscenes
      - models/decision.onnx
      - models/real_training
    params:
      - heldout
      - filter
      - perturb
      - refine3d.seed
      - refine3d.t_max
      - refine3d.threads
    outs:
      - data/heldout
    metrics:
      - metrics/heldout.json:
          cache: false
  detect:
    cmd: python -m stages.detect --params params.yaml --model models/detector --out data/detections --metrics metrics/detector.json
    deps:
      - stages/detect.py
      - src/refineany3d/detector
      - src/refineany3d/render.py
      - src/refineany3d/geometry
      - src/refineany3d/io
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - data/omni3d
    params:
      - detector
    outs:
      - models/detector
      - data/detections
    metrics:
      - metrics/detector.json:
          cache: false
  autolabel:
    cmd: python -m stages.autolabel --params params.yaml --out data/autolabels --metrics metrics/autolabel_labels.json
    deps:
      - stages/autolabel.py
      - src/refineany3d/autolabel
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/geometry
      - src/refineany3d/io
      - src/refineany3d/config.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/provenance.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - data/omni3d
    params:
      - autolabel.inputs
      - autolabel.image_root
      - autolabel.priors_from
      - autolabel.priors_file
      - autolabel.depth_source
      - autolabel.depth_dir
      - autolabel.depth_png_scale
      - autolabel.box2d_field
      - autolabel.inner_fraction
      - autolabel.surface_percentile
      - autolabel.dims
      - autolabel.yaw
      - autolabel.yaw_steps
      - autolabel.degrade
    outs:
      - data/autolabels
    metrics:
      - metrics/autolabel_labels.json:
          cache: false
  train_coupled:
    cmd: python -m stages.train_coupled --params params.yaml --samples data/samples.parquet --crops data/crops --detections data/detections --out-samples data/samples_coupled.parquet --model models/decision_coupled --onnx models/decision_coupled.onnx --metrics metrics/coupled.json
    deps:
      - stages/train_coupled.py
      - src/refineany3d/experiments/coupled.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/decision
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/refine/visualhead.py
      - data/samples.parquet
      - data/crops
      - data/detections
      - data/omni3d
    params:
      - coupled
      - decision
      - export
      - detector.val
      - detector.image_root
      - perturb.min_wireframe_px
      - perturb.crop_size
      - perturb.crop_margin
    outs:
      - data/samples_coupled.parquet
      - models/decision_coupled
      - models/decision_coupled.onnx
    metrics:
      - metrics/coupled.json:
          cache: false
  calibrate_gate:
    cmd: python -m stages.calibrate_gate --params params.yaml --detections data/detections --metrics metrics/gate.json
    deps:
      - stages/calibrate_gate.py
      - src/refineany3d/experiments/gate.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/refine
      - src/refineany3d/eval
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - data/detections
      - data/omni3d
      - models/decision.onnx
      - models/decision_coupled.onnx
    params:
      - experiments.gate_models
      - experiments.groups
      - experiments.t_max
      - experiments.chunk
      - experiments.threads
      - detector.val
      - detector.image_root
    outs:
      - models/decision.onnx.gate.json
      - models/decision_coupled.onnx.gate.json
    metrics:
      - metrics/gate.json:
          cache: false
  crossfit:
    cmd: python -m stages.crossfit --params params.yaml --out data/crossfit --metrics metrics/crossfit.json
    deps:
      - stages/crossfit.py
      - src/refineany3d/detector
      - src/refineany3d/render.py
      - src/refineany3d/geometry
      - src/refineany3d/io
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - data/omni3d
    params:
      - detector
      - scene.crossfit_folds
      - scene.crossfit_seed
    outs:
      - data/crossfit
    metrics:
      - metrics/crossfit.json:
          cache: false
  crossfit_seed1:
    cmd: python -m stages.crossfit --params params.yaml --seed 1 --out data/crossfit_seed1 --metrics metrics/crossfit_seed1.json
    deps:
      - stages/crossfit.py
      - src/refineany3d/detector
      - src/refineany3d/render.py
      - src/refineany3d/geometry
      - src/refineany3d/io
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - data/omni3d
    params:
      - detector
      - scene.crossfit_folds
    outs:
      - data/crossfit_seed1
    metrics:
      - metrics/crossfit_seed1.json:
          cache: false
  calibrate_fusion:
    cmd: python -m stages.calibrate_fusion --params params.yaml --detections data/detections --out models/fusion.json --metrics metrics/fusion.json
    deps:
      - stages/calibrate_fusion.py
      - src/refineany3d/experiments/scene_fusion.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/eval
      - src/refineany3d/config.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/visualhead.py
      - data/detections
      - data/omni3d
    params:
      - scene.priors
      - scene.default
      - scene.shrinks
      - scene.margins
      - scene.n_boot
      - scene.seed
      - detector.val
      - detector.train
      - detector.image_root
      - experiments.groups
    outs:
      - models/fusion.json
    metrics:
      - metrics/fusion.json:
          cache: false
  calibrate_fusion_autolabel:
    cmd: python -m stages.calibrate_fusion --params params.yaml --detections data/autolabels --results-suffix _results --out models/fusion_autolabel.json --metrics metrics/fusion_autolabel.json
    deps:
      - stages/calibrate_fusion.py
      - src/refineany3d/experiments/scene_fusion.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/eval
      - src/refineany3d/config.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/visualhead.py
      - data/autolabels
      - data/omni3d
    params:
      - scene.priors
      - scene.default
      - scene.shrinks
      - scene.margins
      - scene.n_boot
      - scene.seed
      - detector.val
      - detector.train
      - detector.image_root
      - experiments.groups
    outs:
      - models/fusion_autolabel.json
    metrics:
      - metrics/fusion_autolabel.json:
          cache: false
  train_regressor:
    cmd: python -m stages.train_regressor --params params.yaml --crossfit data/crossfit --detections data/detections --fusion models/fusion.json --out models/scene_regressor.json --metrics metrics/scene_regressor.json
    deps:
      - stages/train_regressor.py
      - src/refineany3d/experiments/scene_regressor.py
      - src/refineany3d/experiments/scene_fusion.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/backends/geometric.py
      - src/refineany3d/eval
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends/__init__.py
      - src/refineany3d/refine/backends/cnn.py
      - src/refineany3d/refine/backends/fusion.py
      - src/refineany3d/refine/backends/gated.py
      - src/refineany3d/refine/backends/oracle.py
      - src/refineany3d/refine/backends/registry.py
      - src/refineany3d/refine/backends/trivial.py
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/refine/backends/overlay.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/visualhead.py
      - data/crossfit
      - data/detections
      - data/omni3d
      - models/fusion.json
    params:
      - scene.ridges
      - scene.shrinks
      - scene.margins
      - scene.n_boot
      - scene.seed
      - detector.train
      - detector.val
      - detector.image_root
      - experiments.groups
    outs:
      - models/scene_regressor.json
    metrics:
      - metrics/scene_regressor.json:
          cache: false
  train_gain_head:
    cmd: python -m stages.train_gain_head --params params.yaml --crossfit data/crossfit --detections data/detections --fusion models/fusion.json --out models/gain_head --metrics metrics/gain_head.json
    deps:
      - stages/train_gain_head.py
      - src/refineany3d/experiments/gain_head.py
      - src/refineany3d/experiments/scene_fusion.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/backends/geometric.py
      - src/refineany3d/geometry
      - src/refineany3d/eval
      - src/refineany3d/config.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends/__init__.py
      - src/refineany3d/refine/backends/cnn.py
      - src/refineany3d/refine/backends/fusion.py
      - src/refineany3d/refine/backends/gated.py
      - src/refineany3d/refine/backends/oracle.py
      - src/refineany3d/refine/backends/registry.py
      - src/refineany3d/refine/backends/trivial.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/refine/backends/overlay.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/visualhead.py
      - data/crossfit
      - data/detections
      - data/omni3d
      - models/fusion.json
    params:
      - gain_head
      - scene.n_boot
      - detector.train
      - detector.val
      - detector.image_root
      - experiments.groups
      - experiments.t_max
      - experiments.chunk
    outs:
      - models/gain_head
    metrics:
      - metrics/gain_head.json:
          cache: false
  train_gain_head_cf1:
    cmd: python -m stages.train_gain_head --params params.yaml --crossfit data/crossfit_seed1 --detections data/detections --fusion models/fusion.json --out models/gain_head_cf1 --metrics metrics/gain_head_cf1.json
    deps:
      - stages/train_gain_head.py
      - src/refineany3d/experiments/gain_head.py
      - src/refineany3d/experiments/scene_fusion.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/backends/geometric.py
      - src/refineany3d/geometry
      - src/refineany3d/eval
      - src/refineany3d/config.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends/__init__.py
      - src/refineany3d/refine/backends/cnn.py
      - src/refineany3d/refine/backends/fusion.py
      - src/refineany3d/refine/backends/gated.py
      - src/refineany3d/refine/backends/oracle.py
      - src/refineany3d/refine/backends/registry.py
      - src/refineany3d/refine/backends/trivial.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/refine/backends/overlay.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/visualhead.py
      - data/crossfit_seed1
      - data/detections
      - data/omni3d
      - models/fusion.json
    params:
      - gain_head
      - scene.n_boot
      - detector.train
      - detector.val
      - detector.image_root
      - experiments.groups
      - experiments.t_max
      - experiments.chunk
    outs:
      - models/gain_head_cf1
    metrics:
      - metrics/gain_head_cf1.json:
          cache: false
  train_visual_head:
    cmd: python -m stages.train_visual_head --params params.yaml --crossfit data/crossfit --detections data/detections --fusion models/fusion.json --out models/visual_head --metrics metrics/visual_head.json
    deps:
      - stages/train_visual_head.py
      - src/refineany3d/experiments/visual_head.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/experiments/detbox_eval.py
      - src/refineany3d/experiments/gain_head.py
      - src/refineany3d/experiments/refine3d.py
      - src/refineany3d/experiments/scene_fusion.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/refine/visualhead.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - data/crossfit
      - data/detections
      - data/omni3d
      - models/fusion.json
      - models/decision_cam.onnx
    params:
      - visual_head
      - gain_head
      - filter.min_footprint_px
      - filter.max_truncation
      - filter.min_visibility
      - filter.min_visibility_nuscenes
      - filter.nuscenes_names
      - filter.min_iou_tight_proj
      - filter.max_geom_truncation
      - filter.unknown_passes
      - perturb.crop_size
      - perturb.crop_margin
      - perturb.min_wireframe_px
      - perturb.max_attempts
      - scene.n_boot
      - detector.train
      - detector.val
      - detector.image_root
      - experiments.groups
      - experiments.t_max
      - experiments.chunk
      - experiments.threads
    outs:
      - models/visual_head
    metrics:
      - metrics/visual_head.json:
          cache: false
  evaluate_visual_head:
    cmd: python -m stages.evaluate_visual_head --params params.yaml --model-dir models/visual_head --detections data/detections --out data/visual_head_eval --metrics metrics/visual_head_eval.json
    deps:
      - stages/evaluate_visual_head.py
      - src/refineany3d/experiments/visual_head.py
      - src/refineany3d/experiments/detbox_eval.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/experiments/gain_head.py
      - src/refineany3d/experiments/refine3d.py
      - src/refineany3d/experiments/scene_fusion.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/plugins.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/refine/visualhead.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - data/detections
      - data/omni3d
      - data/kitti
      - models/visual_head
      - models/decision_cam.onnx
    params:
      - experiments
      - refine3d.splits
      - refine3d.seed
      - refine3d.t_max
      - refine3d.max_objects
      - refine3d.threads
      - refine3d.scene_score
      - visual_head.seeds
      - scene.n_boot
      - scene.seed
      - filter.min_footprint_px
      - filter.max_truncation
      - filter.min_visibility
      - filter.min_visibility_nuscenes
      - filter.nuscenes_names
      - filter.min_iou_tight_proj
      - filter.max_geom_truncation
      - filter.unknown_passes
      - perturb.crop_size
      - perturb.crop_margin
      - perturb.min_wireframe_px
      - perturb.max_attempts
    outs:
      - data/visual_head_eval
    metrics:
      - metrics/visual_head_eval.json:
          cache: false
  ceilings:
    cmd: python -m stages.ceilings --params params.yaml --detections data/detections --fusion models/fusion.json --metrics metrics/ceilings.json
    deps:
      - stages/ceilings.py
      - src/refineany3d/experiments/ceilings.py
      - src/refineany3d/experiments/scene_fusion.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/backends/geometric.py
      - src/refineany3d/eval
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends/__init__.py
      - src/refineany3d/refine/backends/cnn.py
      - src/refineany3d/refine/backends/fusion.py
      - src/refineany3d/refine/backends/gated.py
      - src/refineany3d/refine/backends/oracle.py
      - src/refineany3d/refine/backends/registry.py
      - src/refineany3d/refine/backends/trivial.py
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/refine/backends/overlay.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/experiments/error_inputs.py
      - src/refineany3d/refine/visualhead.py
      - data/detections
      - data/omni3d
      - models/fusion.json
    params:
      - detector.val
      - detector.image_root
      - experiments.test
      - experiments.groups
    metrics:
      - metrics/ceilings.json:
          cache: false
  refine:
    cmd: python -m stages.refine --params params.yaml --detections data/detections --autolabels data/autolabels --kitti data/kitti --out data/refined --metrics metrics/refine.json --pictures plots/refine_kitti
    deps:
      - stages/refine.py
      - src/refineany3d/refine
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/geometry
      - src/refineany3d/io
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - data/omni3d
      - data/detections
      - data/autolabels
      - data/kitti
      - models/gain_head
      - models/fusion_autolabel.json
      - models/decision.onnx
      - models/decision_cam.onnx
      - ../shared/data/real/kitti_openpcdet_pr653/data/kitti
      - ../shared/data/real/kitti_reconstructed_from_mmdet3d
    params:
      - refine
      - autolabel.refine_backend
      - experiments.test
      - detector.train
      - detector.image_root
      - kitti.roots
      - kitti.results
    outs:
      - data/refined
      - plots/refine_kitti
    metrics:
      - metrics/refine.json:
          cache: false
  retrain:
    cmd: python -m stages.retrain --params params.yaml --autolabels data/autolabels --refined data/refined/autolabels --out data/retrain --models models/retrain
    deps:
      - stages/retrain.py
      - src/refineany3d/detector
      - src/refineany3d/render.py
      - src/refineany3d/geometry
      - src/refineany3d/io
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/errors.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - data/autolabels
      - data/refined
      - data/omni3d
    params:
      - detector
      - autolabel.retrain_seeds
      - experiments.test
    outs:
      - data/retrain
      - models/retrain
  evaluate_refine3d:
    cmd: python -m stages.evaluate --params params.yaml --metrics metrics --plots plots --only refine3d
    deps:
      - stages/evaluate.py
      - src/refineany3d/refine
      - src/refineany3d/experiments
      - src/refineany3d/eval
      - src/refineany3d/geometry
      - src/refineany3d/io
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/autolabel/depth.py
      - src/refineany3d/autolabel/lift.py
      - src/refineany3d/autolabel/run.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - models/decision
      - models/decision.onnx
      - models/decision_cam.onnx
      - models/decision_coupled.onnx
      - models/decision.onnx.gate.json
      - models/decision_coupled.onnx.gate.json
      - models/decision.int8.onnx
      - models/refiner
      - models/fusion.json
      - models/scene_regressor.json
      - models/gain_head
      - data/omni3d
      - data/kitti
      - ../shared/data/real/kitti_openpcdet_pr653/data/kitti
      - ../shared/data/real/kitti_reconstructed_from_mmdet3d
      - ../shared/data/real/kitti_tiny101
    params:
      - refine3d.splits
      - refine3d.backends
      - refine3d.optional
      - refine3d.backend_max_objects
      - refine3d.seed
      - refine3d.t_max
      - refine3d.max_objects
      - refine3d.threads
      - refine3d.scene_score
      - filter.min_footprint_px
      - filter.max_truncation
      - filter.min_visibility
      - filter.min_visibility_nuscenes
      - filter.nuscenes_names
      - filter.min_iou_tight_proj
      - filter.max_geom_truncation
      - filter.unknown_passes
      - perturb.crop_size
      - perturb.crop_margin
      - perturb.min_wireframe_px
      - perturb.max_attempts
    outs:
      - plots/refine3d
    metrics:
      - metrics/refine3d.json:
          cache: false
      - metrics/refine3d_confusion.json:
          cache: false
  evaluate_refine3d_cot:
    cmd: python -m stages.evaluate --params params.yaml --metrics metrics --plots plots --only refine3d_cot
    deps:
      - stages/evaluate.py
      - src/refineany3d/refine
      - src/refineany3d/experiments
      - src/refineany3d/eval
      - src/refineany3d/geometry
      - src/refineany3d/io
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/autolabel/depth.py
      - src/refineany3d/autolabel/lift.py
      - src/refineany3d/autolabel/run.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - models/refiner_cot
      - data/omni3d
      - data/kitti
      - ../shared/data/real/kitti_openpcdet_pr653/data/kitti
      - ../shared/data/real/kitti_reconstructed_from_mmdet3d
      - ../shared/data/real/kitti_tiny101
    params:
      - refine3d.splits
      - refine3d.cot_backends
      - refine3d.backend_max_objects
      - refine3d.seed
      - refine3d.t_max
      - refine3d.max_objects
      - refine3d.threads
      - refine3d.scene_score
      - filter.min_footprint_px
      - filter.max_truncation
      - filter.min_visibility
      - filter.min_visibility_nuscenes
      - filter.nuscenes_names
      - filter.min_iou_tight_proj
      - filter.max_geom_truncation
      - filter.unknown_passes
      - perturb.crop_size
      - perturb.crop_margin
      - perturb.min_wireframe_px
      - perturb.max_attempts
    outs:
      - plots/refine3d_cot
    metrics:
      - metrics/refine3d_cot.json:
          cache: false
      - metrics/refine3d_cot_confusion.json:
          cache: false
  evaluate_closed_set:
    cmd: python -m stages.evaluate --params params.yaml --metrics metrics --plots plots --only closed_set --detections data/detections --detector-model models/detector
    deps:
      - stages/evaluate.py
      - src/refineany3d/refine
      - src/refineany3d/experiments
      - src/refineany3d/eval
      - src/refineany3d/geometry
      - src/refineany3d/io
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/detector
      - src/refineany3d/autolabel/depth.py
      - src/refineany3d/autolabel/lift.py
      - src/refineany3d/autolabel/run.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/errors.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - data/omni3d
      - data/detections
      - models/detector
      - models/decision
      - models/decision.onnx
      - models/decision_cam.onnx
      - models/decision_coupled.onnx
      - models/decision.onnx.gate.json
      - models/decision_coupled.onnx.gate.json
      - models/fusion.json
      - models/scene_regressor.json
      - models/gain_head
      - models/gain_head_cf1
      - models/refiner
    params:
      - experiments
      - scene.n_boot
      - scene.seed
    outs:
      - plots/gallery
    metrics:
      - metrics/closed_set.json:
          cache: false
    plots:
      - plots/experiments/depth_error_vs_distance.csv:
          cache: false
          x: bin
          y: err
      - plots/experiments/per_category_ap.csv:
          cache: false
          x: category
          y: AP3D
  evaluate_autolabel:
    cmd: python -m stages.evaluate --params params.yaml --metrics metrics --plots plots --only autolabel --detections data/detections --autolabels data/autolabels --retrain data/retrain --refined data/refined
    deps:
      - stages/evaluate.py
      - src/refineany3d/refine
      - src/refineany3d/experiments
      - src/refineany3d/eval
      - src/refineany3d/geometry
      - src/refineany3d/io
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/detector
      - src/refineany3d/autolabel
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/errors.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - data/omni3d
      - data/detections
      - data/autolabels
      - data/retrain
      - data/refined
      - models/fusion_autolabel.json
      - models/decision.onnx
    params:
      - experiments.test
      - experiments.image_root
      - experiments.groups
      - experiments.kitti_dataset
      - experiments.threads
      - autolabel.refine_backend
      - detector.train
    metrics:
      - metrics/autolabel.json:
          cache: false
  evaluate_convergence:
    cmd: python -m stages.evaluate --params params.yaml --metrics metrics --plots plots --only convergence --detections data/detections
    deps:
      - stages/evaluate.py
      - src/refineany3d/refine
      - src/refineany3d/experiments
      - src/refineany3d/eval
      - src/refineany3d/geometry
      - src/refineany3d/io
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/detector
      - src/refineany3d/autolabel/depth.py
      - src/refineany3d/autolabel/lift.py
      - src/refineany3d/autolabel/run.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/errors.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - data/omni3d
      - data/detections
      - models/detector
      - models/decision
      - models/decision.onnx
      - models/decision_coupled.onnx
      - models/decision.onnx.gate.json
      - models/decision_coupled.onnx.gate.json
      - models/fusion.json
      - models/scene_regressor.json
      - models/refiner
    params:
      - experiments.test
      - experiments.image_root
      - experiments.groups
      - experiments.convergence_backends
      - experiments.convergence_k
      - experiments.optional
      - experiments.t_max
      - experiments.threads
      - experiments.chunk
    metrics:
      - metrics/convergence.json:
          cache: false
    plots:
      - plots/experiments/convergence.csv:
          cache: false
          x: K
          y: AP3D
  evaluate_oracle:
    cmd: python -m stages.evaluate --params params.yaml --metrics metrics --plots plots --only oracle --detections data/detections
    deps:
      - stages/evaluate.py
      - src/refineany3d/refine
      - src/refineany3d/experiments
      - src/refineany3d/eval
      - src/refineany3d/geometry
      - src/refineany3d/io
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/imagefile.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/detector
      - src/refineany3d/autolabel
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/errors.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - data/omni3d
      - data/detections
      - data/autolabels
    params:
      - experiments.test
      - experiments.image_root
      - experiments.groups
      - experiments.oracle_match_iou
      - autolabel.inner_fraction
      - autolabel.surface_percentile
      - autolabel.depth_source
      - autolabel.depth_dir
      - autolabel.depth_png_scale
      - autolabel.degrade
    metrics:
      - metrics/oracle.json:
          cache: false
  train_stage1:
    cmd: python -m stages.train_stage1 --params params.yaml --samples data/samples.parquet --cot data/cot.parquet --crops data/crops --out models/stage1 --metrics metrics/vlm_stage1.json
    deps:
      - stages/train_stage1.py
      - src/refineany3d/vlm
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/errors.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/curation/cot/core.py
      - src/refineany3d/curation/cot/nouns.py
      - data/samples.parquet
      - data/cot.parquet
      - data/crops
    params:
      - vlm.model
      - vlm.recipe
      - vlm.from_scratch
      - vlm.tiny
      - vlm.token_scheme
      - vlm.token_init
      - vlm.anchor_word
      - vlm.use_cot
      - vlm.max_pixels
      - vlm.batch_size
      - vlm.grad_accum
      - vlm.seed
      - vlm.gradient_checkpointing
      - vlm.dtype
      - vlm.attn_implementation
      - vlm.checkpoint_every
      - vlm.cpu_threads
      - vlm.data_workers
      - vlm.stage1
    outs:
      - models/stage1
    metrics:
      - metrics/vlm_stage1.json:
          cache: false
  train_stage2:
    cmd: python -m stages.train_stage2 --params params.yaml --samples data/samples.parquet --cot data/cot.parquet --crops data/crops --init models/stage1 --out models/stage2 --metrics metrics/vlm_stage2.json
    deps:
      - stages/train_stage2.py
      - src/refineany3d/vlm
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/errors.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/curation/cot/core.py
      - src/refineany3d/curation/cot/nouns.py
      - data/samples.parquet
      - data/cot.parquet
      - data/crops
      - models/stage1
    params:
      - vlm.model
      - vlm.recipe
      - vlm.from_scratch
      - vlm.token_scheme
      - vlm.use_cot
      - vlm.max_pixels
      - vlm.batch_size
      - vlm.grad_accum
      - vlm.seed
      - vlm.gradient_checkpointing
      - vlm.dtype
      - vlm.attn_implementation
      - vlm.checkpoint_every
      - vlm.cpu_threads
      - vlm.data_workers
      - vlm.stage2
      - vlm.max_cot_tokens
      - vlm.decode_batch_size
      - vlm.eval_max_samples
    outs:
      - models/stage2
    metrics:
      - metrics/vlm_stage2.json:
          cache: false
  export_vlm:
    cmd: python -m stages.export_vlm --params params.yaml --model models/stage2 --out models/refiner --metrics metrics/vlm_export.json
    deps:
      - stages/export_vlm.py
      - src/refineany3d/vlm
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/errors.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/curation/cot/core.py
      - src/refineany3d/curation/cot/nouns.py
      - models/stage2
    params:
      - vlm.export_dtype
      - vlm.max_cot_tokens
      - vlm.infer_use_cot
      - vlm.cpu_threads
      - refine.t_max
    outs:
      - models/refiner
    metrics:
      - metrics/vlm_export.json:
          cache: false
  train_stage2_cot:
    cmd: python -m stages.train_stage2 --params params.yaml --samples data/samples.parquet --cot data/cot.parquet --crops data/crops --init models/stage1 --out models/stage2_cot --metrics metrics/vlm_stage2_cot.json --variant cot
    deps:
      - stages/train_stage2.py
      - src/refineany3d/vlm
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/render.py
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/errors.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/curation/cot/core.py
      - src/refineany3d/curation/cot/nouns.py
      - data/samples.parquet
      - data/cot.parquet
      - data/crops
      - models/stage1
    params:
      - vlm.model
      - vlm.recipe
      - vlm.from_scratch
      - vlm.token_scheme
      - vlm.use_cot
      - vlm.max_pixels
      - vlm.batch_size
      - vlm.grad_accum
      - vlm.seed
      - vlm.gradient_checkpointing
      - vlm.dtype
      - vlm.attn_implementation
      - vlm.checkpoint_every
      - vlm.cpu_threads
      - vlm.data_workers
      - vlm.stage2
      - vlm.max_cot_tokens
      - vlm.decode_batch_size
      - vlm.eval_max_samples
    outs:
      - models/stage2_cot
    metrics:
      - metrics/vlm_stage2_cot.json:
          cache: false
  export_vlm_cot:
    cmd: python -m stages.export_vlm --params params.yaml --model models/stage2_cot --out models/refiner_cot --metrics metrics/vlm_export_cot.json --variant cot
    deps:
      - stages/export_vlm.py
      - src/refineany3d/vlm
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/errors.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/curation/cot/core.py
      - src/refineany3d/curation/cot/nouns.py
      - models/stage2_cot
    params:
      - vlm.export_dtype
      - vlm.max_cot_tokens
      - vlm.infer_use_cot
      - vlm.cpu_threads
      - refine.t_max
    outs:
      - models/refiner_cot
    metrics:
      - metrics/vlm_export_cot.json:
          cache: false
  evaluate_vlm_ablation:
    cmd: python -m stages.evaluate_vlm_ablation --params params.yaml --samples data/samples.parquet --cot data/cot.parquet --crops data/crops --metrics metrics/vlm_ablation.json
    deps:
      - stages/evaluate_vlm_ablation.py
      - src/refineany3d/experiments/vlm_ablation.py
      - src/refineany3d/vlm
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/cot/core.py
      - src/refineany3d/curation/cot/nouns.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/errors.py
      - src/refineany3d/geometry/box.py
      - src/refineany3d/geometry/camera.py
      - src/refineany3d/geometry/project.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - data/samples.parquet
      - data/cot.parquet
      - data/crops
    params:
      - vlm
      - vlm_ablation
    metrics:
      - metrics/vlm_ablation.json:
          cache: false
  report:
    cmd: python -m stages.report --params params.yaml --metrics metrics --plots plots --out reports/index.html
    deps:
      - stages/report.py
      - src/refineany3d/report
      - src/refineany3d/actions.py
      - src/refineany3d/categories.py
      - src/refineany3d/cliargs.py
      - src/refineany3d/config.py
      - src/refineany3d/curation/filter.py
      - src/refineany3d/curation/perturb.py
      - src/refineany3d/decision/codec.py
      - src/refineany3d/decision/model.py
      - src/refineany3d/detector/data.py
      - src/refineany3d/detector/encoding.py
      - src/refineany3d/detector/model.py
      - src/refineany3d/detector/train.py
      - src/refineany3d/errors.py
      - src/refineany3d/eval/bootstrap.py
      - src/refineany3d/eval/coco.py
      - src/refineany3d/eval/decisions.py
      - src/refineany3d/eval/kitti.py
      - src/refineany3d/eval/omni3d.py
      - src/refineany3d/eval/omni3d_rules.py
      - src/refineany3d/experiments/closed_set.py
      - src/refineany3d/experiments/common.py
      - src/refineany3d/geometry
      - src/refineany3d/imagefile.py
      - src/refineany3d/io/atomic.py
      - src/refineany3d/io/convert.py
      - src/refineany3d/io/export_kitti.py
      - src/refineany3d/io/kitti.py
      - src/refineany3d/io/omni3d.py
      - src/refineany3d/io/tables.py
      - src/refineany3d/provenance.py
      - src/refineany3d/refine/backends
      - src/refineany3d/refine/base.py
      - src/refineany3d/refine/fusion.py
      - src/refineany3d/refine/gainhead.py
      - src/refineany3d/refine/loop.py
      - src/refineany3d/refine/predictions.py
      - src/refineany3d/refine/regressor.py
      - src/refineany3d/refine/scene.py
      - src/refineany3d/render.py
      - src/refineany3d/synth/presets.py
      - src/refineany3d/viz.py
      - src/refineany3d/vlm/__init__.py
      - src/refineany3d/vlm/backend.py
      - src/refineany3d/vlm/builder.py
      - src/refineany3d/vlm/corpus.py
      - src/refineany3d/vlm/data.py
      - src/refineany3d/vlm/decode.py
      - src/refineany3d/vlm/prompt.py
      - src/refineany3d/vlm/runinfo.py
      - src/refineany3d/vlm/runtime.py
      - src/refineany3d/vlm/tokens.py
      - src/refineany3d/plugins.py
      - src/refineany3d/decision/context.py
      - src/refineany3d/decision/scene.py
      - src/refineany3d/refine/visualhead.py
      - metrics/closed_set.json
      - metrics/autolabel.json
      - metrics/convergence.json
      - metrics/oracle.json
      - metrics/detector.json
      - metrics/coupled.json
      - metrics/gate.json
      - metrics/fusion.json
      - metrics/scene_regressor.json
      - metrics/ceilings.json
      - metrics/autolabel_labels.json
      - metrics/refine3d.json
      - metrics/refine3d_cot.json
      - metrics/vlm_stage2_cot.json
      - metrics/gain_head.json
      - metrics/bench_refine.json
      - metrics/refine.json
      - metrics/vlm_stage2.json
      - metrics/vlm_ablation.json
      - metrics/real_training.json
      - metrics/heldout.json
      - metrics/camaware.json
      - metrics/detbox.json
      - metrics/detbox_eval.json
      - metrics/detbox_seeds.json
      - metrics/scene_samples.json
      - metrics/scenecnn.json
      - metrics/scenecnn_eval.json
      - metrics/gate_scenecnn.json
      - metrics/scenecnn_seeds.json
      - metrics/scenecnn_seed_gates.json
      - plots/gallery
      - plots/refine_kitti
    params:
      - report
    outs:
      - reports/index.html:
          cache: false
