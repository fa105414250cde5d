# The pipeline. Each stage is `python -m stages.<name>`, a thin CLI over one library function;
# deps list the stage module and the library modules it uses, params only the keys it reads.
stages:
  convert_kitti:
    cmd: python -m stages.convert_kitti --params params.yaml --out data/kitti
    deps:
      - stages/convert_kitti.py
      - src/refineany3d/io
      - src/refineany3d/geometry
      - ../shared/data/real/kitti_openpcdet_pr653/data/kitti
      - ../shared/data/real/kitti_reconstructed_from_mmdet3d
      - ../shared/data/real/kitti_pointgnn_results/results/data
    params:
      - kitti.roots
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
      - data/kitti
    params:
      - kitti.roots
      - kitti.results
      - viz.min_score
      - viz.max_images
    outs:
      - plots/kitti
