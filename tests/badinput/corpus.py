"""The bad-input corpus: small corrupted inputs for every `refineany3d` entry point, each with its
expected outcome (tests/badinput/test_corpus.py runs them).

A case starts from a fresh copy of one GOOD workspace (`make_workspace`): a one-frame KITTI root
(160x120 PNG, calib, one Car row), its Omni3D dataset JSON, the row as an Omni3D results JSON
and as a KITTI result folder. The case corrupts a copy, names the command line, and says what
must happen: the exit status (2 for bad input), words the message must contain (the file and
the record), words it must not (a password). Every case also checks, whatever it expects:
no Python traceback, no input file changed, and on a failure no output written.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

W, H = 160, 120
K = [[100.0, 0.0, 79.5], [0.0, 100.0, 59.5], [0.0, 0.0, 1.0]]
P2 = "P2: 100 0 79.5 0 0 100 59.5 0 0 0 1 0"
CAR = "Car 0.00 0 -0.20 60.00 45.00 100.00 75.00 1.50 1.60 3.90 0.50 1.50 10.00 0.00"


def write_png(path: Path, w: int = W, h: int = H, seed: int = 0) -> None:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.random.default_rng(seed).integers(0, 255, (h, w, 3), dtype=np.uint8)
    assert cv2.imwrite(str(path), img)


def add_frame(root: Path, stem: str, rows: list[str], seed: int = 0) -> None:
    tr = root / "training"
    write_png(tr / "image_2" / f"{stem}.png", seed=seed)
    (tr / "calib").mkdir(parents=True, exist_ok=True)
    (tr / "calib" / f"{stem}.txt").write_text(P2 + "\n")
    (tr / "label_2").mkdir(parents=True, exist_ok=True)
    (tr / "label_2" / f"{stem}.txt").write_text("".join(r + "\n" for r in rows))


def make_workspace(base: Path) -> Path:
    """The good inputs every case starts from (built once per session, copied per case)."""
    from refineany3d.io import kitti_results_dir_to_predictions, kitti_root_to_omni3d, save_omni3d, save_results

    add_frame(base / "kitti", "000000", [CAR])
    save_omni3d(kitti_root_to_omni3d(base / "kitti"), base / "ds.json")
    (base / "results").mkdir()
    (base / "results" / "000000.txt").write_text(CAR + " 0.9000\n")
    from refineany3d.io import load_omni3d

    preds, _ = kitti_results_dir_to_predictions(base / "results", load_omni3d(base / "ds.json"))
    save_results(preds, base / "pred.json")
    (base / "params.yaml").write_text("seed: 0\n")
    return base


@dataclass
class Case:
    """One corrupted input and what must happen."""

    entry: str  # the entry point: "convert kitti", "refine", ...
    name: str
    setup: Callable[[Path], list[str]]  # corrupts the workspace, returns the argv after `refineany3d`
    rc: int = 2
    says: tuple[str, ...] = ()  # the message (stderr for a failure, stdout for success) contains each
    never_says: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ("out", "out.json", "o")  # paths (under the workspace) a failure must not create
    changes_allowed: tuple[str, ...] = ()  # inputs the case itself is allowed to change (none by default)
    timeout: float = 60.0
    extra: dict = field(default_factory=dict)

    @property
    def id(self) -> str:
        return f"{self.entry.replace(' ', '-')}:{self.name}"


CASES: list[Case] = []


def case(entry: str, name: str, **kw):
    def register(fn: Callable[[Path], list[str]]):
        CASES.append(Case(entry, name, fn, **kw))
        return fn

    return register


# ------------------------------------------------------------------ helpers that corrupt


def edit_json(path: Path, fn) -> None:
    raw = json.loads(path.read_text())
    fn(raw)
    path.write_text(json.dumps(raw))


def second_image(raw: dict, image_id: int = 1, file_path: str | None = None) -> None:
    """A copy of image 0 (and its annotations) as another image."""
    im = dict(raw["images"][0], id=image_id)
    if file_path:
        im["file_path"] = file_path
    raw["images"].append(im)
    for a in list(raw["annotations"]):
        raw["annotations"].append(dict(a, id=a["id"] + 100000 * image_id, image_id=image_id))


def same_stem_dataset(w: Path) -> None:
    """Two images whose files share the stem 000000 (in different folders)."""
    write_png(w / "kitti" / "other" / "000000.png", seed=1)
    edit_json(w / "ds.json", lambda raw: second_image(raw, 1, "other/000000.png"))


def binary(path: Path) -> None:
    path.write_bytes(bytes(range(256)) * 4)


def text_png(path: Path) -> None:
    path.write_text("this is not a picture\n")


def base_refine(w: Path, model: str = "always-ok", *extra: str) -> list[str]:
    return [
        "refine",
        "--pred",
        str(w / "pred.json"),
        "--dataset",
        str(w / "ds.json"),
        "--image-root",
        str(w / "kitti"),
        "--model",
        model,
        "--out",
        str(w / "out.json"),
        *extra,
    ]


def base_bench(w: Path, *extra: str, model: str = "always-ok") -> list[str]:
    return [
        "bench",
        "refine3d",
        "--dataset",
        str(w / "ds.json"),
        "--image-root",
        str(w / "kitti"),
        "--model",
        model,
        "--out",
        str(w / "out.json"),
        *extra,
    ]


IMG = "kitti/training/image_2/000000.png"
LABEL = "kitti/training/label_2/000000.txt"
CALIB = "kitti/training/calib/000000.txt"

# ------------------------------------------------------------------ convert kitti


@case("convert kitti", "good input converts", rc=0, says=("1 images, 1 annotations",), outputs=())
def _(w):
    return ["convert", "kitti", str(w / "kitti"), "--out", str(w / "out.json")]


@case("convert kitti", "text file named .png", says=("000000.png", "frame 000000", "not a readable image"))
def _(w):
    text_png(w / IMG)
    return ["convert", "kitti", str(w / "kitti"), "--out", str(w / "out.json")]


@case("convert kitti", "--out onto a label file", says=("--out", "inside the input folder"))
def _(w):
    return ["convert", "kitti", str(w / "kitti"), "--out", str(w / LABEL)]


@case("convert kitti", "--out is the root", says=("--out", "is the input root"))
def _(w):
    return ["convert", "kitti", str(w / "kitti"), "--out", str(w / "kitti")]


@case("convert kitti", "--out is an existing folder", says=("--out", "existing folder"))
def _(w):
    (w / "out.json").mkdir()
    return ["convert", "kitti", str(w / "kitti"), "--out", str(w / "out.json")]


@case("convert kitti", "missing root", says=("nosuch", "label_2"))
def _(w):
    return ["convert", "kitti", str(w / "nosuch"), "--out", str(w / "out.json")]


@case("convert kitti", "binary label file", says=("000000.txt", "not a text file"))
def _(w):
    binary(w / LABEL)
    return ["convert", "kitti", str(w / "kitti"), "--out", str(w / "out.json")]


@case("convert kitti", "singular P2", says=("calib/000000.txt", "P2", "not a camera matrix"))
def _(w):
    (w / CALIB).write_text("P2: 100 0 79.5 0 0 100 59.5 0 0 0 0 0\n")
    return ["convert", "kitti", str(w / "kitti"), "--out", str(w / "out.json")]


@case("convert kitti", "non-numeric label field", says=("000000.txt", "line 1", "non-numeric"))
def _(w):
    (w / LABEL).write_text(CAR.replace("10.00", "ten") + "\n")
    return ["convert", "kitti", str(w / "kitti"), "--out", str(w / "out.json")]


@case("convert kitti", "missing calib file", says=("calib/000000.txt", "frame 000000", "calib file not found"))
def _(w):
    (w / CALIB).unlink()
    return ["convert", "kitti", str(w / "kitti"), "--out", str(w / "out.json")]


@case("convert kitti", "frame not named by number", says=("abc.txt", "frame abc", "named by number"))
def _(w):
    add_frame(w / "kitti", "abc", [CAR])
    return ["convert", "kitti", str(w / "kitti"), "--out", str(w / "out.json")]


@case("convert kitti", "unknown KITTI type", says=("000000.txt", "line 1", "unknown KITTI type"))
def _(w):
    (w / LABEL).write_text(CAR.replace("Car", "Spaceship") + "\n")
    return ["convert", "kitti", str(w / "kitti"), "--out", str(w / "out.json")]


# ------------------------------------------------------------------ convert kitti-results


def results_argv(w: Path, folder: str = "results", out: str = "out.json") -> list[str]:
    return ["convert", "kitti-results", str(w / folder), "--dataset", str(w / "ds.json"), "--out", str(w / out)]


@case("convert kitti-results", "good input converts", rc=0, says=("1 predictions",), outputs=())
def _(w):
    return results_argv(w)


@case("convert kitti-results", "mistyped folder", says=("nosuch", "result folder not found"))
def _(w):
    return results_argv(w, "nosuch")


@case("convert kitti-results", "folder without result files", says=("empty", "no KITTI result files"))
def _(w):
    (w / "empty").mkdir()
    return results_argv(w, "empty")


@case("convert kitti-results", "row behind the camera (z < 0)", says=("000000.txt", "line 1", "behind the camera"))
def _(w):
    (w / "results" / "000000.txt").write_text(CAR.replace(" 10.00 ", " -10.00 ") + " 0.9\n")
    return results_argv(w)


@case("convert kitti-results", "two images with one file stem", says=("ds.json", "images[1] (id 1)", "file stem"))
def _(w):
    same_stem_dataset(w)
    return results_argv(w)


@case("convert kitti-results", "DontCare row", says=("000000.txt", "line 1 (DontCare)"))
def _(w):
    (w / "results" / "000000.txt").write_text("DontCare -1 -1 -10 1 2 3 4 -1 -1 -1 -1000 -1000 -1000 -10 0.5\n")
    return results_argv(w)


@case("convert kitti-results", "--out is the dataset", says=("--out", "is the input --dataset"))
def _(w):
    return results_argv(w, out="ds.json")


@case("convert kitti-results", "--out inside the result folder", says=("--out", "inside the input folder"))
def _(w):
    return results_argv(w, out="results/out.json")


@case("convert kitti-results", "binary dataset file", says=("ds.json", "not a UTF-8 text file"))
def _(w):
    binary(w / "ds.json")
    return results_argv(w)


@case("convert kitti-results", "result file of a frame not in the dataset", says=("000009.txt", "no image with stem"))
def _(w):
    (w / "results" / "000009.txt").write_text(CAR + " 0.5\n")
    return results_argv(w)


@case("convert kitti-results", "15-column row", says=("000000.txt", "line 1", "expected 15 or 16 columns"))
def _(w):
    (w / "results" / "000000.txt").write_text(CAR + " 0.9 extra\n")
    return results_argv(w)


# ------------------------------------------------------------------ convert to-kitti


def to_kitti_argv(w: Path, *extra: str) -> list[str]:
    return ["convert", "to-kitti", "--dataset", str(w / "ds.json"), "--out", str(w / "out"), *extra]


@case("convert to-kitti", "good input converts", rc=0, says=("1 rows in 1 files",), outputs=())
def _(w):
    return to_kitti_argv(w)


@case("convert to-kitti", "two images with one file stem", says=("ds.json", "images[1] (id 1)", "file stem"))
def _(w):
    same_stem_dataset(w)
    return to_kitti_argv(w)


@case(
    "convert to-kitti",
    "prediction of an unknown image",
    says=("pred.json", "prediction[0] (image_id 7)", "not in the dataset"),
)
def _(w):
    edit_json(w / "pred.json", lambda raw: raw[0].update(image_id=7))
    return to_kitti_argv(w, "--pred", str(w / "pred.json"))


@case("convert to-kitti", "string image id", says=("ds.json", "images[0]", "must be an integer"))
def _(w):
    edit_json(w / "ds.json", lambda raw: raw["images"][0].update(id="000000"))
    return to_kitti_argv(w)


@case("convert to-kitti", "duplicate image id", says=("ds.json", "images[1] (id 0)", "duplicate id 0"))
def _(w):
    edit_json(w / "ds.json", lambda raw: second_image(raw, 0, "training/image_2/000001.png"))
    return to_kitti_argv(w)


@case("convert to-kitti", "duplicate annotation id", says=("ds.json", "annotations[1]", "duplicate id"))
def _(w):
    edit_json(w / "ds.json", lambda raw: raw["annotations"].append(dict(raw["annotations"][0])))
    return to_kitti_argv(w)


@case("convert to-kitti", "--out is an existing file", says=("--out", "existing file"))
def _(w):
    (w / "out").write_text("keep me\n")
    return to_kitti_argv(w)


@case("convert to-kitti", "--out is the dataset", says=("--out", "is the input --dataset"))
def _(w):
    return ["convert", "to-kitti", "--dataset", str(w / "ds.json"), "--out", str(w / "ds.json")]


# ------------------------------------------------------------------ viz


def viz_argv(w: Path, *extra: str) -> list[str]:
    return ["viz", "--dataset", str(w / "ds.json"), "--image-root", str(w / "kitti"), "--out", str(w / "out"), *extra]


@case("viz", "good input draws", rc=0, says=("1 pictures",), outputs=())
def _(w):
    return viz_argv(w, "--pred", str(w / "pred.json"))


@case("viz", "--out is the image root", says=("--out", "is the input --image-root"))
def _(w):
    return ["viz", "--dataset", str(w / "ds.json"), "--image-root", str(w / "kitti"), "--out", str(w / "kitti")]


@case("viz", "text file named .png", says=("ds.json", "image id 0", "cannot read image"))
def _(w):
    text_png(w / IMG)
    return viz_argv(w)


@case("viz", "truncated predictions JSON", says=("pred.json", "malformed or truncated JSON"))
def _(w):
    (w / "pred.json").write_text((w / "pred.json").read_text()[:50])
    return viz_argv(w, "--pred", str(w / "pred.json"))


@case("viz", "--max-images 0", says=("--max-images", "must be >= 1"))
def _(w):
    return viz_argv(w, "--max-images", "0")


@case("viz", "missing image file", says=("ds.json", "images[0]", "not found under the image root"))
def _(w):
    (w / IMG).unlink()
    return viz_argv(w)


# ------------------------------------------------------------------ refine


@case("refine", "good input refines", rc=0, says=("1 objects",), outputs=())
def _(w):
    return base_refine(w)


@case("refine", "--out is the dataset", says=("--out", "is the input --dataset"))
def _(w):
    return base_refine(w)[:-1] + [str(w / "ds.json")]


@case("refine", "--out is the predictions", says=("--out", "is the input --pred"))
def _(w):
    return base_refine(w)[:-1] + [str(w / "pred.json")]


@case("refine", "--trace is --out", says=("--out", "--trace", "same path"))
def _(w):
    return base_refine(w, "always-ok", "--trace", str(w / "out.json"))


@case("refine", "--out folder inside the KITTI --pred folder", says=("--out", "inside the input folder --pred"))
def _(w):
    return [
        "refine",
        "--pred",
        str(w / "results"),
        "--dataset",
        str(w / "ds.json"),
        "--image-root",
        str(w / "kitti"),
        "--model",
        "always-ok",
        "--out",
        str(w / "results" / "refined"),
    ]


@case("refine", "duplicate image id", says=("ds.json", "images[1] (id 0)", "duplicate id 0"))
def _(w):
    write_png(w / "kitti" / "training" / "image_2" / "000001.png", seed=1)
    edit_json(w / "ds.json", lambda raw: second_image(raw, 0, "training/image_2/000001.png"))
    return base_refine(w)


@case("refine", "KITTI folder, two images with one stem", says=("ds.json", "images[1] (id 1)", "file stem"))
def _(w):
    same_stem_dataset(w)
    return [
        "refine",
        "--pred",
        str(w / "results"),
        "--dataset",
        str(w / "ds.json"),
        "--image-root",
        str(w / "kitti"),
        "--model",
        "always-ok",
        "--out",
        str(w / "out"),
    ]


@case("refine", "KITTI row behind the camera", says=("000000.txt", "line 1", "behind the camera"))
def _(w):
    (w / "results" / "000000.txt").write_text(CAR.replace(" 10.00 ", " -10.00 ") + " 0.9\n")
    return [
        "refine",
        "--pred",
        str(w / "results"),
        "--dataset",
        str(w / "ds.json"),
        "--image-root",
        str(w / "kitti"),
        "--model",
        "always-ok",
        "--out",
        str(w / "out"),
    ]


for _t in ("0", "-1"):
    case("refine", f"--t-max {_t}", says=("--t-max", "must be >= 1"))(
        lambda w, t=_t: base_refine(w, "always-ok", "--t-max", t)
    )
for _t in ("0", "-3"):
    case("refine", f"--threads {_t}", says=("--threads", "must be >= 1"))(
        lambda w, t=_t: base_refine(w, "always-ok", "--threads", t)
    )


@case("refine", "truncated .onnx", says=("m.onnx", "not a loadable ONNX"))
def _(w):
    import onnx
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["batch", 3, 32, 32])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, ["batch", 3, 32, 32])
    model = helper.make_model(helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y]))
    data = model.SerializeToString()
    onnx.checker.check_model(model)
    (w / "m.onnx").write_bytes(data[: len(data) // 2])
    return base_refine(w, str(w / "m.onnx"))


@case("refine", "text file named .onnx", says=("m.onnx", "not a loadable ONNX"))
def _(w):
    (w / "m.onnx").write_text("not a model\n")
    return base_refine(w, str(w / "m.onnx"))


@case("refine", "garbage .pt", says=("m.pt", "not a readable torch checkpoint"))
def _(w):
    binary(w / "m.pt")
    return base_refine(w, str(w / "m.pt"))


@case("refine", "vlm: on an empty folder", says=("vlmdir", "not a loadable RefineAny3D VLM folder"))
def _(w):
    (w / "vlmdir").mkdir()
    return base_refine(w, f"vlm:{w / 'vlmdir'}")


@case("refine", "vllm: URL with a password, unreachable", says=("user:***@127.0.0.1",), never_says=("s3cret",))
def _(w):
    return base_refine(w, "vllm:http://user:s3cret@127.0.0.1:9/v1")


@case("refine", "vllm: contract that is not one", says=("action_tokens.json", "no instruction"))
def _(w):
    (w / "contract").mkdir()
    (w / "contract" / "action_tokens.json").write_text(json.dumps({"scheme": "factored"}))
    return base_refine(w, f"vllm:http://127.0.0.1:9/v1,{w / 'contract'}")


@case(
    "refine",
    "dataset width/height differ from the file",
    says=("ds.json", "image id 0", "but the dataset says 320x240"),
)
def _(w):
    edit_json(w / "ds.json", lambda raw: raw["images"][0].update(width=320, height=240))
    return base_refine(w)


@case("refine", "string image id in the predictions", says=("pred.json", "prediction[0]", "must be an integer"))
def _(w):
    edit_json(w / "pred.json", lambda raw: raw[0].update(image_id="0"))
    return base_refine(w)


@case("refine", "text file named .png", says=("000000.png", "cannot read image"))
def _(w):
    text_png(w / IMG)
    return base_refine(w)


@case("refine", "unknown backend", says=("unknown decision backend 'nonsense'",))
def _(w):
    return base_refine(w, "nonsense")


# ------------------------------------------------------------------ bench refine3d


@case("bench refine3d", "--t-max 0", says=("--t-max", "must be >= 1"))
def _(w):
    return base_bench(w, "--t-max", "0")


@case("bench refine3d", "--max-objects -1", says=("--max-objects", "must be >= 0"))
def _(w):
    return base_bench(w, "--max-objects", "-1")


@case("bench refine3d", "--threads 0", says=("--threads", "must be >= 1"))
def _(w):
    return base_bench(w, "--threads", "0")


@case("bench refine3d", "--out is the dataset", says=("--out", "is the input --dataset"))
def _(w):
    return base_bench(w)[:-1] + [str(w / "ds.json")]


@case("bench refine3d", "malformed --params", says=("params.yaml", "not valid YAML"))
def _(w):
    (w / "params.yaml").write_text("filter: [unclosed\n")
    return base_bench(w, "--params", str(w / "params.yaml"))


@case("bench refine3d", "--params with an unknown key", says=("params.yaml", "not a valid params file"))
def _(w):
    (w / "params.yaml").write_text("filter:\n  no_such_threshold: 3\n")
    return base_bench(w, "--params", str(w / "params.yaml"))


@case("bench refine3d", "missing --params", says=("nosuch.yaml", "params file not found"))
def _(w):
    return base_bench(w, "--params", str(w / "nosuch.yaml"))


@case("bench refine3d", "garbage .pt", says=("m.pt", "not a readable torch checkpoint"))
def _(w):
    binary(w / "m.pt")
    return base_bench(w, model=str(w / "m.pt"))


@case("bench refine3d", "binary dataset file", says=("ds.json", "not a UTF-8 text file"))
def _(w):
    binary(w / "ds.json")
    return base_bench(w)


# ------------------------------------------------------------------ eval omni3d / kitti


def eval_omni3d_argv(w: Path, out: str = "out.json") -> list[str]:
    return ["eval", "omni3d", "--gt", str(w / "ds.json"), "--pred", str(w / "pred.json"), "--out", str(w / out)]


@case("eval omni3d", "--out is the predictions", says=("--out", "is the input --pred"))
def _(w):
    return eval_omni3d_argv(w, "pred.json")


@case("eval omni3d", "binary predictions file", says=("pred.json", "not a UTF-8 text file"))
def _(w):
    binary(w / "pred.json")
    return eval_omni3d_argv(w)


@case("eval omni3d", "string image id in the predictions", says=("pred.json", "prediction[0]", "must be an integer"))
def _(w):
    edit_json(w / "pred.json", lambda raw: raw[0].update(image_id="zero"))
    return eval_omni3d_argv(w)


@case("eval omni3d", "duplicate image id in the GT", says=("ds.json", "images[1] (id 0)", "duplicate id 0"))
def _(w):
    edit_json(w / "ds.json", lambda raw: second_image(raw, 0, "training/image_2/000001.png"))
    return eval_omni3d_argv(w)


def eval_kitti_argv(w: Path, gt: str = "kitti/training/label_2", pred: str = "results", out: str = "out.json"):
    return ["eval", "kitti", "--gt", str(w / gt), "--pred", str(w / pred), "--out", str(w / out)]


@case("eval kitti", "--out inside the GT folder", says=("--out", "inside the input folder --gt"))
def _(w):
    return eval_kitti_argv(w, out="kitti/training/label_2/ap.json")


@case("eval kitti", "binary result file", says=("000000.txt", "not a text file"))
def _(w):
    binary(w / "results" / "000000.txt")
    return eval_kitti_argv(w)


@case("eval kitti", "mistyped result folder", says=("nosuch",))
def _(w):
    return eval_kitti_argv(w, pred="nosuch")


# ------------------------------------------------------------------ synth


@case("synth", "--workers 0", says=("workers must be >= 1",))
def _(w):
    return ["synth", "--out", str(w / "out"), "--preset", "tiny", "--quiet", "--workers", "0"]


@case("synth", "--out is an existing file", says=("--out", "existing file"))
def _(w):
    (w / "out").write_text("keep me\n")
    return ["synth", "--out", str(w / "out"), "--preset", "tiny", "--quiet"]


@case("synth", "--images -1", says=("--images must be >= 0",))
def _(w):
    return ["synth", "--out", str(w / "out"), "--preset", "tiny", "--quiet", "--images", "-1"]


# ------------------------------------------------------------------ image files (refineany3d.imagefile)


def truncated_png(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def truncated_jpeg(path: Path) -> None:
    """A JPEG of the right size cut off half-way (the bytes are JPEG whatever the file's name)."""
    import cv2

    ok, buf = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8))
    path.write_bytes(buf.tobytes()[: len(buf) // 2])


def wrong_size_png(path: Path) -> None:
    write_png(path, w=W + 40, h=H)


def loose_bench(w: Path) -> list[str]:
    """bench refine3d with a filter that keeps the workspace's one small Car (so its image is read)."""
    (w / "params.yaml").write_text("filter:\n  min_footprint_px: 4\n  min_iou_tight_proj: 0.0\n")
    return base_bench(w, "--params", str(w / "params.yaml"))


@case("bench refine3d", "good input scores", rc=0, outputs=())
def _(w):
    return loose_bench(w)


for _entry, _argv in (("refine", base_refine), ("bench refine3d", loose_bench), ("viz", viz_argv)):
    for _name, _fn, _says in (
        ("truncated PNG", truncated_png, "truncated PNG"),
        ("truncated JPEG", truncated_jpeg, "truncated JPEG"),
        ("image size differs from the dataset", wrong_size_png, "200x120 but the dataset says 160x120"),
    ):

        def _setup(w, fn=_fn, argv=_argv):
            argv = argv(w)
            fn(w / IMG)
            return argv

        case(_entry, _name, says=("000000.png", _says, "ds.json", "image id 0"))(_setup)


def fresh_copy(base: Path, dest: Path) -> Path:
    shutil.copytree(base, dest)
    return dest
