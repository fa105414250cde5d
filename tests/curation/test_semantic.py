"""Stage `semantic_filter` end to end: crops -> judge -> keep rule -> judged.parquet,
rejects_semantic.parquet, the retention table, the run description and the contact sheet; with
the heuristic stand-in, with the OpenAI-compatible backend against a real HTTP server (answer
cache across reruns, server outage, key never written), sharded (the Prefect flow's path), the
DVC stage CLI, the Prefect flow itself, and the real KITTI frames."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from refineany3d.config import Params, SemanticFilterConfig
from refineany3d.curation.judges import JudgeUnavailable, prompt_hash
from refineany3d.curation.semantic import (
    JUDGMENT_SCHEMA,
    Outputs,
    judge_shard,
    merge_shards,
    read_annotations,
    run_semantic_filter,
)
from refineany3d.errors import DataError

from .chat_server import ChatServer, judgment_dict

REPO = Path(__file__).resolve().parents[2]
SECRET = "sk-semantic-test-DO-NOT-WRITE-77"
UNSET = [-1.0, -1.0, -1.0, -1.0]
K = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]
# ann_id -> (dataset, image, category, expected heuristic verdict: "" kept, else the reject reason's start)
CASES = {
    1: ("SynthA", "a.png", "car", ""),
    2: ("SynthA", "a.png", "pedestrian", "occlusion=heavy"),
    3: ("SynthA", "a.png", "bus", "recognizable=false"),
    4: ("SynthB", "b.png", "van", "image_quality=poor"),
    5: ("SynthA", "missing.png", "car", "image unreadable"),
    6: ("SynthA", "a.png", "sofa", "no 2D box"),
    7: ("SynthB", "a.png", "chair", ""),
}
OBJECT_BOX = [350.0, 150.0, 520.0, 300.0]


def scene_image() -> np.ndarray:
    """Left half flat grey (nothing to see), right half textured, with a distinct object."""
    rng = np.random.default_rng(3)
    img = np.full((480, 640, 3), 128, np.uint8)
    img[:, 320:] = rng.integers(40, 200, (480, 320, 3)).astype(np.uint8)
    img[150:300, 350:520] = rng.integers(0, 255, (150, 170, 3)).astype(np.uint8)
    cv2.circle(img, (435, 225), 50, (250, 200, 30), -1)
    return img


def ann_row(ann_id: int, dataset: str, image: str, category: str, tight, proj, visibility: float = 1.0) -> dict:
    return {
        "ann_id": ann_id,
        "image_id": hash(image) % 1000,
        "dataset": dataset,
        "split": "train",
        "source_file": f"Omni3D/{dataset}_train.json",
        "image_root": "images",
        "file_path": image,
        "width": 640,
        "height": 480,
        "K": K,
        "category_id": 1,
        "category_name": category,
        "center_cam": [0.0, 0.8, 12.0],
        "dimensions": [1.8, 1.5, 4.0],
        "R_cam": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
        "bbox2D_tight": tight,
        "bbox2D_proj": proj,
        "bbox2D_trunc": proj,
        "truncation": 0.0,
        "visibility": visibility,
        "depth": 12.0,
        "s_obj": 2.43,
        "geom_truncation": 0.0,
        "iou_tight_proj": 0.95 if tight != UNSET and proj != UNSET else float("nan"),
    }


@pytest.fixture
def tiny(tmp_path: Path) -> dict:
    """tmp_path/images/{a,b}.png and tmp_path/annotations.parquet covering every verdict."""
    img = scene_image()
    (tmp_path / "images").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "a.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(tmp_path / "images" / "b.png"), cv2.cvtColor(cv2.GaussianBlur(img, (0, 0), 6.0), cv2.COLOR_RGB2BGR))
    boxes = {
        1: (OBJECT_BOX, OBJECT_BOX),
        2: (OBJECT_BOX, OBJECT_BOX),
        3: ([60.0, 150.0, 230.0, 300.0],) * 2,
        4: (OBJECT_BOX, OBJECT_BOX),
        5: (OBJECT_BOX, OBJECT_BOX),
        6: (UNSET, UNSET),
        7: (UNSET, OBJECT_BOX),
    }
    rows = [
        ann_row(a, ds, im, cat, *boxes[a], visibility=0.2 if a == 2 else 1.0) for a, (ds, im, cat, _) in CASES.items()
    ]
    path = tmp_path / "annotations.parquet"
    pq.write_table(pa.Table.from_pylist(rows), path)
    return {"base": tmp_path, "annotations": path, "out": outputs(tmp_path / "out")}


def outputs(d: Path) -> Outputs:
    return Outputs(
        d / "judged.parquet",
        d / "rejects_semantic.parquet",
        d / "retention_semantic.json",
        d / "semantic_run.json",
        d / "semantic_examples.png",
    )


def cfg_for(tmp: Path, **kw) -> SemanticFilterConfig:
    return SemanticFilterConfig(cache_dir=str(tmp / "cache"), **kw)


def openai_cfg(tmp: Path, server: ChatServer, **kw) -> SemanticFilterConfig:
    opts = dict(
        backend="openai",
        base_url=server.base_url,
        model="Qwen/Qwen3-VL-30B-A3B-Instruct",
        timeout_s=2.0,
        max_retries=1,
        backoff_s=0.01,
        malformed_retries=1,
        concurrency=3,
    )
    opts.update(kw)
    return cfg_for(tmp, **opts)


def same_table(a: pa.Table, b: pa.Table) -> bool:
    """Equal schema and values, NaN equal to NaN (Table.equals says NaN != NaN)."""
    return a.schema == b.schema and json.dumps(a.to_pylist()) == json.dumps(b.to_pylist())


def read_outputs(out: Outputs) -> tuple[pa.Table, pa.Table, dict, dict]:
    return (
        pq.read_table(out.judged),
        pq.read_table(out.rejects),
        json.loads(out.metrics.read_text()),
        json.loads(out.run.read_text()),
    )


# ------------------------------------------------------------------------------- heuristic


def test_heuristic_run_keeps_and_rejects_with_named_fields(tiny):
    res = run_semantic_filter(
        cfg_for(tiny["base"]), tiny["annotations"], tiny["out"], base=tiny["base"], progress=False
    )
    judged, rejects, ret, run = read_outputs(tiny["out"])
    table_in = read_annotations(tiny["annotations"])
    assert judged.num_rows + rejects.num_rows == table_in.num_rows == res["records_in"] == len(CASES)
    assert sorted(judged.column("ann_id").to_pylist() + rejects.column("ann_id").to_pylist()) == sorted(CASES)
    assert sorted(judged.column("ann_id").to_pylist()) == [a for a, c in CASES.items() if not c[3]]
    for r in rejects.to_pylist():
        assert (
            r["stage"] == "semantic_filter" and r["sample_id"] == "" and r["reason"].startswith(CASES[r["ann_id"]][3])
        )
        assert r["record"] == f"Omni3D/{CASES[r['ann_id']][0]}_train.json: ann_id {r['ann_id']}"
    assert rejects.column_names == ["stage", "ann_id", "sample_id", "record", "reason"]
    assert judged.column_names == table_in.column_names + JUDGMENT_SCHEMA.names
    row = {r["ann_id"]: r for r in judged.to_pylist()}
    assert row[7]["judge_box_source"] == "proj" and row[1]["judge_box_source"] == "tight"
    assert {r["judge_backend"] for r in row.values()} == {"heuristic-standin"}
    assert all(r["judge_stand_in"] and r["judge_prompt_hash"] == prompt_hash() for r in row.values())
    assert row[1]["K"] == K and row[1]["predicted_category"] == "car" and row[1]["category_agreement"] == "agree"
    # retention: after geometric -> after semantic per dataset, stand-in named
    assert ret["stand_in"] and ret["judge_backend"] == "heuristic-standin"
    by_ds = {r["dataset"]: r for r in ret["datasets"]}
    assert (by_ds["SynthA"]["after_geometric"], by_ds["SynthA"]["after_semantic"]) == (5, 1)
    assert (by_ds["SynthB"]["after_geometric"], by_ds["SynthB"]["after_semantic"]) == (2, 1)
    assert by_ds["SynthA"]["rejected_by_field"] == {
        "image_unreadable": 1,
        "no_2d_box": 1,
        "occlusion": 1,
        "recognizable": 1,
    }
    assert ret["total"]["pct"] == round(100 * 2 / 7, 1)
    assert "STAND-IN" in tiny["out"].metrics.with_suffix(".md").read_text()
    # run description
    assert run["judge"]["backend"] == "heuristic-standin" and run["judge"]["stand_in"] is True
    assert run["prompt"]["hash"] == prompt_hash() and "{claimed}" in run["prompt"]["user_template"]
    assert len(run["git"]["sha"]) in (40, 7) or run["git"]["sha"] == "unknown"
    assert run["params"]["backend"] == "heuristic" and run["counts"]["records_in"] == 7
    sheet = cv2.imread(str(tiny["out"].examples))
    assert sheet is not None and sheet.shape[1] == 4 * 336 and sheet.shape[0] >= 336


def test_heuristic_run_is_deterministic(tiny):
    cfg = cfg_for(tiny["base"])
    run_semantic_filter(cfg, tiny["annotations"], tiny["out"], base=tiny["base"], progress=False)
    first = pq.read_table(tiny["out"].judged)
    second_out = outputs(tiny["base"] / "out2")
    run_semantic_filter(cfg, tiny["annotations"], second_out, base=tiny["base"], progress=False)
    assert same_table(pq.read_table(second_out.judged), first)


def test_bad_input_tables_are_named_errors(tiny, tmp_path):
    with pytest.raises(DataError, match="not found"):
        read_annotations(tmp_path / "nope.parquet")
    bad = tmp_path / "bad.parquet"
    pq.write_table(pa.table({"ann_id": [1]}), bad)
    with pytest.raises(DataError, match="missing columns"):
        read_annotations(bad)
    run_semantic_filter(cfg_for(tiny["base"]), tiny["annotations"], tiny["out"], base=tiny["base"], progress=False)
    with pytest.raises(DataError, match="judged.parquet"):
        read_annotations(tiny["out"].judged)


# ------------------------------------------------------------------------- OpenAI-compatible


def test_openai_backend_applies_the_rule_and_caches_across_reruns(tiny, monkeypatch):
    monkeypatch.setenv("REFINEANY3D_API_KEY", SECRET)
    answers = {
        "pedestrian": judgment_dict("chair", category_agreement="conflict"),
        "bus": judgment_dict("bus", box_tightness="wrong"),
        "van": judgment_dict("van", occlusion="partial"),
    }
    script = {"car": ["500", "ok"], "chair": ["malformed"]}
    with ChatServer(script, answers) as srv:
        cfg = openai_cfg(tiny["base"], srv)
        res = run_semantic_filter(cfg, tiny["annotations"], tiny["out"], base=tiny["base"], progress=False)
        n_first = len(srv.hits)
        rerun = outputs(tiny["base"] / "rerun")
        res2 = run_semantic_filter(cfg, tiny["annotations"], rerun, base=tiny["base"], progress=False)
    # 5 crops reach the server (5: unreadable image, 6: no box); car needed a retry, chair 2 malformed answers
    assert n_first == 5 + 1 + 1 and len(srv.hits) == n_first, "the rerun asked the server again"
    assert all(h["auth"] == f"Bearer {SECRET}" for h in srv.hits)
    assert (res["cache"], res2["cache"]) == ({"hits": 0, "misses": 5}, {"hits": 5, "misses": 0})
    judged, rejects, ret, run = read_outputs(tiny["out"])
    assert sorted(judged.column("ann_id").to_pylist()) == [1, 4]
    reasons = {r["ann_id"]: r["reason"] for r in rejects.to_pylist()}
    assert reasons[2].startswith("category_agreement=conflict") and "'chair'" in reasons[2]
    assert reasons[3].startswith("box_tightness=wrong") and reasons[7].startswith("judge answer malformed")
    assert set(judged.column("judge_backend").to_pylist()) == {"openai-compat"}
    assert set(judged.column("judge_model").to_pylist()) == {"Qwen/Qwen3-VL-30B-A3B-Instruct"}
    assert not ret["stand_in"] and run["judge"]["api_key_set"] is True and run["judge"]["stand_in"] is False
    assert same_table(pq.read_table(rerun.judged), judged) and same_table(pq.read_table(rerun.rejects), rejects)
    for f in list(tiny["out"].judged.parent.iterdir()) + list((tiny["base"] / "cache").iterdir()):
        assert SECRET.encode() not in f.read_bytes(), f"API key written to {f}"


def test_openai_outage_fails_the_run_and_a_rerun_asks_only_what_is_missing(tiny):
    with ChatServer({"van": ["500"]}) as srv:
        with pytest.raises(JudgeUnavailable, match="1 request"):
            run_semantic_filter(
                openai_cfg(tiny["base"], srv), tiny["annotations"], tiny["out"], base=tiny["base"], progress=False
            )
    assert not tiny["out"].judged.exists() and not tiny["out"].rejects.exists()
    with ChatServer() as srv2:
        res = run_semantic_filter(
            openai_cfg(tiny["base"], srv2), tiny["annotations"], tiny["out"], base=tiny["base"], progress=False
        )
    assert [h["category"] for h in srv2.hits] == ["van"] and res["cache"] == {"hits": 4, "misses": 1}
    assert res["kept"] + res["rejected"] == len(CASES)


# ---------------------------------------------------------------------------- shards, CLI, flow


def test_sharded_run_equals_the_single_run(tiny):
    cfg = cfg_for(tiny["base"])
    run_semantic_filter(cfg, tiny["annotations"], tiny["out"], base=tiny["base"], progress=False)
    shard_dir, merged = tiny["base"] / "shards", outputs(tiny["base"] / "merged")
    stats = [judge_shard(cfg, tiny["annotations"], k, 3, shard_dir, tiny["base"]) for k in range(3)]
    assert sum(s["records_in"] for s in stats) == len(CASES)
    merge_shards(cfg, tiny["annotations"], shard_dir, 3, merged, tiny["base"])
    assert same_table(pq.read_table(merged.judged), pq.read_table(tiny["out"].judged))
    assert same_table(pq.read_table(merged.rejects), pq.read_table(tiny["out"].rejects))
    assert json.loads(merged.metrics.read_text()) == json.loads(tiny["out"].metrics.read_text())
    with pytest.raises(FileNotFoundError, match="shard 3"):
        merge_shards(cfg, tiny["annotations"], shard_dir, 4, merged, tiny["base"])


def test_geometric_retention_adds_the_raw_column(tiny, tmp_path):
    geo = tmp_path / "retention.json"
    geo.write_text(
        json.dumps(
            {
                "datasets": [
                    {"dataset": "SynthA", "raw": 50, "after_geometric": 5},
                    {"dataset": "SynthB", "raw": 4, "after_geometric": 2},
                ]
            }
        )
    )
    run_semantic_filter(
        cfg_for(tiny["base"]),
        tiny["annotations"],
        tiny["out"],
        base=tiny["base"],
        geometric_retention=geo,
        progress=False,
    )
    ret = json.loads(tiny["out"].metrics.read_text())
    assert ret["total"]["raw"] == 54 and ret["datasets"][0]["pct_geometric"] == 10.0
    assert "Anns (raw)" in tiny["out"].metrics.with_suffix(".md").read_text()


def write_params(tmp: Path, **section) -> Path:
    import yaml

    path = tmp / "params.yaml"
    path.write_text(yaml.safe_dump({"semantic_filter": {"cache_dir": str(tmp / "cache"), **section}}))
    return path


def test_stage_cli(tiny):
    out = tiny["out"]
    params = write_params(tiny["base"])
    cmd = [
        sys.executable,
        "-m",
        "stages.semantic_filter",
        "--params",
        str(params),
        "--annotations",
        str(tiny["annotations"]),
        "--judged",
        str(out.judged),
        "--rejects",
        str(out.rejects),
        "--metrics",
        str(out.metrics),
        "--run",
        str(out.run),
        "--examples",
        str(out.examples),
        "--no-progress",
    ]
    # image_root "images" is relative to the working directory, as in the DVC pipeline
    res = subprocess.run(
        cmd, cwd=tiny["base"], capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(REPO)}
    )
    assert res.returncode == 0, res.stderr
    assert "7 in -> 2 kept" in res.stdout and "STAND-IN" in res.stdout
    assert pq.read_table(out.judged).num_rows == 2


@pytest.mark.slow
def test_prefect_flow_retries_a_shard_and_matches_the_stage(tiny):
    """The Prefect flow (temporary server, thread-pool runner, 2 shards) against the HTTP server:
    the shard holding 'van' fails (HTTP 500 beyond the client's retries), Prefect retries the task,
    the cache keeps the retry from asking the others again; the stage then answers everything from
    the cache and writes the same tables."""
    from dataclasses import asdict

    from flows.runners import make_task_runner
    from flows.semantic import semantic_filter_flow

    flow_out = outputs(tiny["base"] / "flow")
    paths = {k: str(getattr(flow_out, k)) for k in ("judged", "rejects", "metrics", "run", "examples")}
    with ChatServer({"van": ["500", "500", "ok"]}) as srv:
        cfg = openai_cfg(tiny["base"], srv)
        res = semantic_filter_flow.with_options(task_runner=make_task_runner("threads", 2))(
            asdict(cfg),
            str(tiny["annotations"]),
            2,
            str(tiny["base"] / "flow_shards"),
            paths,
            base=str(tiny["base"]),
            shard_retries=1,
            shard_retry_delay_s=0,
        )
        asked = {c: srv.hits_for(c) for c in ("car", "pedestrian", "bus", "van", "chair")}
        run_semantic_filter(cfg, tiny["annotations"], tiny["out"], base=tiny["base"], progress=False)
        n_after_stage = len(srv.hits)
    assert asked == {"car": 1, "pedestrian": 1, "bus": 1, "van": 3, "chair": 1}
    assert n_after_stage == sum(asked.values()), "the stage asked again although everything was cached"
    assert (res["records_in"], res["kept"] + res["rejected"]) == (7, 7) and len(res["shards"]) == 2
    assert same_table(pq.read_table(flow_out.judged), pq.read_table(tiny["out"].judged))
    assert same_table(pq.read_table(flow_out.rejects), pq.read_table(tiny["out"].rejects))
    assert json.loads(flow_out.run.read_text())["judge"]["backend"] == "openai-compat"


def test_a_chunk_without_any_answer_stops_the_run_early(tiny):
    with ChatServer({c: ["500"] for c in ("car", "pedestrian", "bus", "van", "chair")}) as srv:
        with pytest.raises(JudgeUnavailable):
            run_semantic_filter(
                openai_cfg(tiny["base"], srv, chunk_size=2, max_retries=1),
                tiny["annotations"],
                tiny["out"],
                base=tiny["base"],
                progress=False,
            )
    # chunks are whole images: the first holds a.png's 4 crops (2 tries each); b.png's van is never asked
    assert len(srv.hits) == 4 * 2 and srv.hits_for("van") == 0, "it kept asking after a chunk went unanswered"


# ------------------------------------------------------------------------------------- config


def test_params_section_defaults_to_the_named_stand_in():
    cfg = Params.from_yaml(REPO / "params.yaml").semantic_filter
    assert cfg.backend == "heuristic"
    with pytest.raises(ValueError, match="backend"):
        replace(cfg, backend="gpt")
    with pytest.raises(ValueError, match="checkpoint"):
        replace(cfg, backend="transformers", checkpoint="")


# ---------------------------------------------------------------------------------- real KITTI


def test_real_kitti_frames(kitti_roots, tmp_path):
    from refineany3d.config import FilterConfig
    from refineany3d.curation.filter import filter_files, write_parquet
    from refineany3d.io import kitti_root_to_omni3d, save_omni3d

    root = kitti_roots["pr653"].resolve()
    save_omni3d(kitti_root_to_omni3d(root), tmp_path / "kitti.json")
    geo = filter_files([tmp_path / "kitti.json"], root, FilterConfig())
    write_parquet(geo.kept, tmp_path / "annotations.parquet")
    out = outputs(tmp_path / "out")
    res = run_semantic_filter(cfg_for(tmp_path), tmp_path / "annotations.parquet", out, base=tmp_path, progress=False)
    judged, rejects, ret, _ = read_outputs(out)
    assert res["records_in"] == geo.kept.num_rows > 0 and judged.num_rows + rejects.num_rows == res["records_in"]
    assert [r["dataset"] for r in ret["datasets"]] == ["KITTI"]
    assert judged.num_rows >= 1, "clear, unoccluded KITTI objects must survive the stand-in"


def test_an_empty_table_writes_empty_outputs(tiny):
    empty = read_annotations(tiny["annotations"]).slice(0, 0)
    path = tiny["base"] / "empty.parquet"
    pq.write_table(empty, path)
    res = run_semantic_filter(cfg_for(tiny["base"]), path, tiny["out"], base=tiny["base"], progress=False)
    assert (res["records_in"], res["kept"], res["rejected"]) == (0, 0, 0)
    assert pq.read_table(tiny["out"].judged).num_rows == 0 and cv2.imread(str(tiny["out"].examples)) is not None
