"""`refineany3d synth` command line, params section `data`, and the DVC stage `data`."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from refineany3d.cli import main
from refineany3d.config import DataConfig, Params
from refineany3d.synth import PRESETS, SynthError, resolve_preset

REPO = Path(__file__).resolve().parents[2]


def test_cli_writes_a_small_dataset(tmp_path, capsys):
    rc = main(
        [
            "synth",
            "--out",
            str(tmp_path / "d"),
            "--images",
            "3",
            "--seed",
            "1",
            "--preset",
            "tiny",
            "--workers",
            "1",
            "--regimes",
            "tabletop",
            "--quiet",
        ]
    )
    assert rc == 0
    assert "synth: " in capsys.readouterr().out
    assert (tmp_path / "d" / "Omni3D" / "SynthTabletop_train.json").is_file()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--images", "-1"], "--images must be >= 0"),
        (["--regimes", "street,moon"], "unknown regimes"),
        (["--workers", "0"], "workers must be >= 1"),
    ],
)
def test_bad_input_is_a_clear_error(tmp_path, capsys, args, message):
    rc = main(["synth", "--out", str(tmp_path / "d"), "--preset", "tiny", "--quiet", *args])
    assert rc == 2 and message in capsys.readouterr().err


def test_unwritable_output_and_unknown_preset_are_clear_errors(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["synth", "--out", str(blocker / "sub"), "--preset", "tiny", "--quiet"]) == 2
    assert "not writable" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["synth", "--out", str(tmp_path), "--preset", "huge"])
    with pytest.raises(SynthError, match="unknown preset"):
        resolve_preset("huge")


def test_presets_split_plan():
    sizes = resolve_preset("demo").split_sizes()
    assert sizes == {"train": 630, "val": 90, "test": 180}
    assert resolve_preset("tiny", images=0).split_sizes() == {"train": 0, "val": 0, "test": 0}
    assert sum(resolve_preset("demo", images=7).split_sizes().values()) == 7


def test_params_data_section_and_dvc_stage():
    data = Params.from_yaml(REPO / "params.yaml").data
    assert data.preset in PRESETS and data.images >= 0
    stage = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    assert next(iter(stage)) == "data"
    assert stage["data"]["outs"] == ["data/omni3d"]
    assert all(p.startswith("data.") for p in stage["data"]["params"])
    with pytest.raises(ValueError, match="data.preset"):
        DataConfig(preset="huge")
    with pytest.raises(ValueError, match="data.images"):
        DataConfig(images=-5)


def test_zero_images_still_writes_every_file_empty(tmp_path):
    from refineany3d.io import load_omni3d
    from refineany3d.synth import generate

    generate(tmp_path, resolve_preset("tiny", images=0), workers=1, regimes=("room",), progress=False)
    files = sorted(p.name for p in (tmp_path / "Omni3D").glob("*.json"))
    assert files == sorted(
        f"SynthRoom_{s}.json"
        for s in ("train", "val", "test", "test_novel", "test_cam0.5", "test_cam0.75", "test_cam1.5")
    )
    assert all(not load_omni3d(tmp_path / "Omni3D" / f).images for f in files)
