"""Write an Omni3D dataset (or results) as a KITTI label_2 / result folder, one txt per image.

GT rows come from annotation_to_kitti (exact inverse of the KITTI import); prediction rows use
the projected cuboid clipped to the image as their 2D box, as the KITTI devkit expects.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import DataError
from .convert import OMNI3D_TO_KITTI, annotation_to_kitti, image_cam_offset, prediction_to_kitti
from .kitti import KittiObject, write_label_file
from .omni3d import images_by_stem, load_omni3d, load_results


def kitti_type_of(pred: dict) -> str:
    name = pred.get("category_name", "")
    return pred.get("kitti_type") or OMNI3D_TO_KITTI.get(name, name.capitalize() or str(pred["category_id"]))


def write_kitti_folder(
    dataset_path: str | Path, out_dir: str | Path, pred_path: str | Path | None = None
) -> tuple[int, int]:
    """Write NNNNNN.txt per image (named by the image file's stem); returns (files, rows).
    Two images with the same stem, or a prediction of an image the dataset does not have, are a
    DataError before anything is written."""
    ds = load_omni3d(dataset_path)
    images_by_stem(ds)  # one file per image: stems must be unique
    rows: dict[int, list[KittiObject]] = {int(im["id"]): [] for im in ds.images}
    images = ds.image_by_id()
    if pred_path is None:
        for ann in ds.annotations:
            rows[int(ann["image_id"])].append(annotation_to_kitti(ann, image_cam_offset(images[int(ann["image_id"])])))
    else:
        for i, pred in enumerate(load_results(pred_path)[0]):
            image = images.get(int(pred["image_id"]))
            if image is None:
                raise DataError(
                    pred_path,
                    f"prediction[{i}] (image_id {pred['image_id']})",
                    f"image_id {pred['image_id']} is not in the dataset {dataset_path}",
                )
            rows[int(image["id"])].append(
                prediction_to_kitti(pred, ds.camera(image), image_cam_offset(image), kitti_type_of(pred))
            )
    for image_id, objs in rows.items():
        write_label_file(Path(out_dir) / f"{Path(images[image_id]['file_path']).stem}.txt", objs)
    return len(rows), sum(len(v) for v in rows.values())
