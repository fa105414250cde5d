"""Readers and writers: Omni3D dataset / results JSON, KITTI label / calib / result txt."""

from .atomic import atomic_write_bytes, atomic_write_json, atomic_write_text
from .convert import (
    annotation_to_kitti,
    image_cam_offset,
    kitti_results_dir_to_predictions,
    kitti_root_to_omni3d,
    prediction_to_kitti,
)
from .kitti import KittiCalib, KittiObject, read_calib_file, read_label_file, write_label_file
from .omni3d import (
    Omni3DDataset,
    annotation_box,
    load_omni3d,
    load_results,
    make_prediction,
    normalise_file_path,
    prediction_box,
    save_omni3d,
    save_results,
)

__all__ = [
    "KittiCalib",
    "KittiObject",
    "Omni3DDataset",
    "annotation_box",
    "annotation_to_kitti",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "image_cam_offset",
    "kitti_results_dir_to_predictions",
    "kitti_root_to_omni3d",
    "load_omni3d",
    "load_results",
    "make_prediction",
    "normalise_file_path",
    "prediction_box",
    "prediction_to_kitti",
    "read_calib_file",
    "read_label_file",
    "save_omni3d",
    "save_results",
    "write_label_file",
]
