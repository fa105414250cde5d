# RefineAny3D pipeline parameters. Each top-level section is one dataclass in
# src/refineany3d/config.py (the docstrings there say what every key means); an unknown key is
# an error. Override one value for a run with `dvc exp run -S section.key=value`.

kitti:
  # Real KITTI-layout folders (ROOT/training/{image_2,label_2,calib}), name -> path relative to
  # the repository. The defaults are the project's shared real frames (see ../shared/data/real).
  roots:
    kitti_pr653: ../shared/data/real/kitti_openpcdet_pr653/data/kitti
    kitti_mmdet3d: ../shared/data/real/kitti_reconstructed_from_mmdet3d
  # KITTI result folders (16-column rows with scores) drawn as predictions on a root.
  results:
    kitti_pr653: ../shared/data/real/kitti_pointgnn_results/results/data
    kitti_mmdet3d: ../shared/data/real/kitti_pointgnn_results/results/data
  split: training        # sub-folder holding image_2 / label_2 / calib
  cam_offset: p2         # camera-2 offset: p2 = K^-1 P2[:,3] (default) or none

viz:
  min_score: 0.0         # predictions below this score are not drawn
  max_images: 0          # per dataset; 0 = all
