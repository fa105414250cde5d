"""Stage `evaluate_heldout`: the held-out real check, run once at the end and never tuned on. The
nuScenes frames in ../shared/data/real (an mmdetection3d info file, read by
refineany3d.io.mmdet3d) are converted to Omni3D and scored with the Refine3D protocol (the
training filter and perturbation, 9 slots per object, T_max 2) for the pipeline's models: the CNN
decision model, the synthetic-only and mixed twins of stage train_real, and the baselines.

    python -m stages.evaluate_heldout --params params.yaml --out data/heldout/nuscenes.json \
        --metrics metrics/heldout.json

SUN RGB-D is not scored: its two usable objects are too few, and the second fixture's camera
matrix is not a valid K R (../shared/data/real/README.md).
"""

from __future__ import annotations

from pathlib import Path

from ..config import Params
from ..errors import DataError
from ..io.atomic import atomic_write_json
from ..io.mmdet3d import nuscenes_info_to_omni3d
from ..io.omni3d import save_omni3d
from .refine3d import build_test_set, headline, score_backend


def run_heldout(p: Params, out_json: str | Path, metrics: str | Path, progress: bool = True) -> dict:
    """Convert, build the perturbed test set, score every backend of heldout.backends."""
    from ..refine.backends import make_decider, spec_model_path

    info = Path(p.heldout.nuscenes_info)
    path = save_omni3d(nuscenes_info_to_omni3d(info), Path(out_json))
    ts = build_test_set([{"dataset": str(path), "image_root": str(info.parent)}], p.filter, p.perturb, p.refine3d.seed)
    if not ts.samples:
        raise DataError(path, None, f"no held-out test samples {ts.accounting}")
    rows, skipped = {}, []
    for spec in p.heldout.backends:
        if spec not in ("geometric", "always-ok", "random") and not spec_model_path(spec).exists():
            skipped.append(spec)
            continue
        m = score_backend(ts, make_decider(spec, threads=p.refine3d.threads, seed=p.refine3d.seed), p.refine3d.t_max)
        rows[spec] = headline(m)
        if progress:
            print(f"heldout nuscenes {spec:>40}: DirAcc {m['DirAcc']:5.1f}  FullAcc {m['FullAcc']:5.1f}  n {m['n']}")
    result = {
        "experiment": "heldout",
        "note": "held-out real frames (nuScenes v1.0-mini, 6 cameras of one sample), scored once, never tuned on; "
        "the CNN models are the CPU STAND-IN for the VLM",
        "source": str(info),
        "accounting": ts.accounting,
        "rows": {"nuscenes": rows},
        "skipped_backends": skipped,
    }
    atomic_write_json(Path(metrics), result, indent=2)
    return result


__all__ = ["run_heldout"]
