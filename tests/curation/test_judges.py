"""Semantic judges: the Judgment schema and keep rule, the heuristic stand-in's cues, the
OpenAI-compatible client against a real HTTP server on 127.0.0.1 (500s, 429, timeouts, malformed
answers, Bearer key, bounded concurrency), the disk cache, and the local transformers backend on
a tiny random Qwen3-VL checkpoint built here (skipped when transformers is not installed)."""

from __future__ import annotations

import base64
import json
import logging

import cv2
import numpy as np
import pytest

from refineany3d.categories import OMNI3D_50_NAMES
from refineany3d.curation.judges import (
    CLOSED_SET,
    CachedJudge,
    HeuristicJudge,
    Judgment,
    MalformedAnswer,
    OpenAICompatJudge,
    ResponseCache,
    ServerConfigError,
    api_key_from_env,
    keep_decision,
    parse_judgment,
    prompt_hash,
)
from refineany3d.curation.judges import base as judges_base
from refineany3d.curation.semantic import make_request

from .chat_server import ChatServer, judgment_dict

SECRET = "sk-test-NEVER-LOG-THIS-3f9a"


def scene(seed: int = 0, w: int = 640, h: int = 480) -> np.ndarray:
    """A textured RGB image with a distinct textured 'object' at (250..390, 180..300)."""
    rng = np.random.default_rng(seed)
    img = np.full((h, w, 3), 90, np.uint8)
    img[:] = (rng.integers(60, 120, (h, w, 1))).astype(np.uint8)
    img[180:300, 250:390] = rng.integers(0, 255, (120, 140, 3)).astype(np.uint8)
    cv2.rectangle(img, (260, 190), (380, 290), (255, 40, 40), 3)
    return img


def req_for(img: np.ndarray, box=(250.0, 180.0, 390.0, 300.0), category: str = "car", ann_id: int = 1, **meta):
    cols = {
        "ann_id": [ann_id],
        "category_name": [category],
        "bbox2D_proj": [meta.pop("proj", list(box))],
        **{k: [v] for k, v in meta.items()},
    }
    return make_request(cols, 0, img, list(box))


# ------------------------------------------------------------------------- schema and keep rule


def test_closed_set_is_omni3d_50_plus_four():
    assert len(CLOSED_SET) == 54 and set(OMNI3D_50_NAMES) < set(CLOSED_SET) and "other" in CLOSED_SET


def test_parse_judgment_accepts_fenced_json_and_normalises_category():
    text = "```json\n" + json.dumps(judgment_dict("Traffic_Cone")) + "\n```"
    assert parse_judgment(text).predicted_category == "traffic cone"


@pytest.mark.parametrize(
    "text, match",
    [
        ("The object is a car.", "no JSON object"),
        ('{"recognizable": true,', "invalid JSON"),
        (json.dumps(judgment_dict("spaceship")), "predicted_category"),
        (json.dumps({**judgment_dict("car"), "occlusion": "total"}), "occlusion"),
        (json.dumps({**judgment_dict("car"), "extra": 1}), "extra"),
        (json.dumps({"recognizable": True}), "schema"),
    ],
)
def test_parse_judgment_rejects_bad_answers(text, match):
    with pytest.raises(MalformedAnswer, match=match):
        parse_judgment(text)


def test_keep_rule_names_the_first_failing_field():
    ok = Judgment.model_validate(judgment_dict("car"))
    assert keep_decision(ok, "car")[0]
    assert keep_decision(
        ok.model_copy(
            update={
                "category_agreement": "uncertain",
                "occlusion": "partial",
                "image_quality": "fair",
                "box_tightness": "loose",
            }
        ),
        "car",
    )[0]
    cases = {
        "recognizable": False,
        "category_agreement": "conflict",
        "occlusion": "heavy",
        "edge_truncation": "heavy",
        "box_tightness": "wrong",
        "image_quality": "poor",
    }
    for name, worst in cases.items():
        keep, reason = keep_decision(ok.model_copy(update={name: worst}), "car")
        assert not keep and reason.startswith(f"{name}=")
    both = ok.model_copy(update={"occlusion": "heavy", "image_quality": "poor"})
    assert keep_decision(both, "car")[1].startswith("occlusion=")


def test_prompt_hash_is_stable_and_follows_the_template(monkeypatch):
    h = prompt_hash()
    assert h == prompt_hash() and len(h) == 16
    monkeypatch.setattr(judges_base, "USER_PROMPT_TEMPLATE", judges_base.USER_PROMPT_TEMPLATE + " Be brief.")
    assert judges_base.prompt_hash() != h


def test_schema_requires_every_key_and_forbids_others():
    schema = judges_base.judgment_schema()
    assert set(schema["required"]) == set(Judgment.model_fields) and schema["additionalProperties"] is False


# ---------------------------------------------------------------------------- heuristic stand-in


def test_heuristic_is_a_named_deterministic_stand_in():
    judge = HeuristicJudge()
    assert judge.backend == "heuristic-standin" and judge.describe()["stand_in"] is True
    r = req_for(scene(), visibility=1.0, truncation=0.0, iou_tight_proj=0.95)
    a, b = judge.judge([r, r])
    assert a.judgment == b.judgment
    j = a.judgment
    assert (j.recognizable, j.image_quality, j.occlusion, j.edge_truncation, j.box_tightness) == (
        True,
        "good",
        "none",
        "none",
        "tight",
    )
    assert j.predicted_category == "car" and j.category_agreement == "agree"


def test_heuristic_image_cues_degrade_quality():
    img = scene()
    judge = HeuristicJudge()
    quality = lambda im: judge.judge([req_for(im)])[0].judgment.image_quality  # noqa: E731
    assert quality(cv2.GaussianBlur(img, (0, 0), 2.0)) in ("fair", "poor")
    assert quality(cv2.GaussianBlur(img, (0, 0), 6.0)) == "poor"
    assert quality((img * 0.05).astype(np.uint8)) == "poor"


def test_heuristic_sees_no_object_on_flat_background():
    flat = np.full((480, 640, 3), 128, np.uint8)
    j = HeuristicJudge().judge([req_for(flat)])[0].judgment
    assert not j.recognizable and j.predicted_category == "other" and j.category_agreement == "uncertain"
    assert not keep_decision(j, "car")[0]


def test_heuristic_metadata_and_geometry_cues():
    img, judge = scene(), HeuristicJudge()
    occluded = judge.judge([req_for(img, visibility=0.2)])[0].judgment
    assert occluded.occlusion == "heavy"
    loose = judge.judge([req_for(img, visibility=-1.0, iou_tight_proj=0.4)])[0].judgment
    assert loose.box_tightness == "wrong" and loose.occlusion == "heavy"
    cut = judge.judge([req_for(img, box=(500.0, 180.0, 640.0, 300.0), proj=[500.0, 180.0, 900.0, 300.0])])[0]
    assert cut.judgment.edge_truncation == "heavy"
    edge = judge.judge([req_for(img, box=(0.0, 180.0, 140.0, 300.0))])[0].judgment
    assert edge.edge_truncation == "partial"
    unknown_cat = judge.judge([req_for(img, category="misc")])[0].judgment
    assert unknown_cat.predicted_category == "other" and unknown_cat.category_agreement == "uncertain"


def test_heuristic_tiny_box_is_not_recognizable():
    j = HeuristicJudge().judge([req_for(scene(), box=(300.0, 200.0, 308.0, 230.0))])[0].judgment
    assert not j.recognizable


# ------------------------------------------------------------------------ OpenAI-compatible client


def client(server: ChatServer, **kw) -> OpenAICompatJudge:
    opts = dict(api_key=SECRET, concurrency=4, timeout_s=0.5, max_retries=2, malformed_retries=1, backoff_s=0.01)
    opts.update(kw)
    return OpenAICompatJudge(server.base_url, "Qwen/Qwen3-VL-30B-A3B-Instruct", **opts)


def test_client_sends_image_schema_and_bearer_key():
    img = scene()
    r = req_for(img)
    with ChatServer() as srv:
        out = client(srv).judge([r])[0]
    assert out.status == "ok" and out.judgment.predicted_category == "car" and out.attempts == 1
    hit = srv.hits[0]
    assert hit["path"] == "/v1/chat/completions" and hit["auth"] == f"Bearer {SECRET}"
    body = hit["body"]
    assert body["response_format"]["type"] == "json_schema"
    assert body["response_format"]["json_schema"]["schema"]["required"] == list(Judgment.model_fields)
    part = body["messages"][-1]["content"][0]
    assert part["type"] == "image_url" and part["image_url"]["url"].startswith("data:image/png;base64,")
    png = base64.b64decode(part["image_url"]["url"].split(",", 1)[1])
    sent = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert sent.shape == (336, 336, 3) and np.array_equal(sent, r.image)
    assert np.any(np.all(sent == (255, 0, 0), axis=-1)), "the red 2D box is in the picture"


@pytest.mark.parametrize(
    "mode, key", [("vllm_structured_outputs", "structured_outputs"), ("guided_json", "guided_json")]
)
def test_client_structured_output_modes(mode, key):
    with ChatServer() as srv:
        assert client(srv, structured_output=mode).judge([req_for(scene())])[0].status == "ok"
    assert key in srv.hits[0]["body"] and "response_format" not in srv.hits[0]["body"]


def test_client_retries_500_429_and_timeouts():
    img = scene()
    script = {"car": ["500", "500", "ok"], "bus": ["429", "ok"], "van": ["sleep", "ok"]}
    with ChatServer(script, sleep_s=1.5) as srv:
        outs = client(srv).judge([req_for(img, category=c, ann_id=k) for k, c in enumerate(["car", "bus", "van"])])
    assert [o.status for o in outs] == ["ok", "ok", "ok"]
    assert [o.attempts for o in outs] == [3, 2, 2]
    assert (srv.hits_for("car"), srv.hits_for("bus"), srv.hits_for("van")) == (3, 2, 2)


def test_client_gives_up_as_unavailable_after_max_retries():
    with ChatServer({"car": ["500"]}) as srv:
        out = client(srv, max_retries=2).judge([req_for(scene())])[0]
    assert out.status == "unavailable" and "HTTP 500" in out.error and srv.hits_for("car") == 3


def test_client_asks_again_on_malformed_then_records_it():
    img = scene()
    script = {"car": ["malformed", "ok"], "bus": ["malformed"], "van": ["badschema"], "sofa": ["envelope"]}
    with ChatServer(script) as srv:
        outs = client(srv, malformed_retries=2).judge(
            [req_for(img, category=c, ann_id=k) for k, c in enumerate(["car", "bus", "van", "sofa"])]
        )
    assert outs[0].status == "ok" and srv.hits_for("car") == 2
    for o, cat in zip(outs[1:], ["bus", "van", "sofa"]):
        assert o.status == "malformed" and "after 3 answer(s)" in o.error and srv.hits_for(cat) == 3


def test_client_config_error_raises_at_once():
    with ChatServer({"car": ["400"]}) as srv, pytest.raises(ServerConfigError, match="HTTP 400"):
        client(srv).judge([req_for(scene())])
    assert srv.hits_for("car") == 1


def test_client_concurrency_is_bounded():
    img = scene()
    with ChatServer(delay_s=0.15) as srv:
        outs = client(srv, concurrency=3, timeout_s=5).judge([req_for(img, ann_id=k) for k in range(9)])
    assert all(o.status == "ok" for o in outs) and len(srv.hits) == 9
    assert 2 <= srv.peak_in_flight <= 3


def test_api_key_is_never_logged_or_cached(tmp_path, caplog, monkeypatch):
    monkeypatch.setenv("REFINEANY3D_API_KEY", SECRET)
    assert api_key_from_env("REFINEANY3D_API_KEY") == SECRET
    caplog.set_level(logging.DEBUG)
    img = scene()
    with ChatServer({"car": ["500", "malformed", "ok"]}) as srv:
        inner = client(srv, api_key=api_key_from_env("REFINEANY3D_API_KEY"))
        judge = CachedJudge(inner, ResponseCache(tmp_path / "cache"))
        assert judge.judge([req_for(img)])[0].status == "ok"
        assert SECRET not in repr(inner) and SECRET not in json.dumps(judge.describe())
    assert all(h["auth"] == f"Bearer {SECRET}" for h in srv.hits)
    assert "retrying" in caplog.text and SECRET not in caplog.text
    assert SECRET not in (tmp_path / "cache" / "responses.jsonl").read_text()


def test_no_key_sends_no_authorization_header(monkeypatch):
    monkeypatch.delenv("REFINEANY3D_API_KEY", raising=False)
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with ChatServer() as srv:
        client(srv, api_key=api_key_from_env("REFINEANY3D_API_KEY")).judge([req_for(scene())])
    assert srv.hits[0]["auth"] is None


# -------------------------------------------------------------------------------------- cache


def test_cache_answers_a_rerun_without_asking(tmp_path):
    img = scene()
    reqs = [req_for(img, category=c, ann_id=k) for k, c in enumerate(["car", "bus"])]
    with ChatServer({"bus": ["malformed"]}) as srv:
        first = CachedJudge(client(srv), ResponseCache(tmp_path)).judge(reqs)
        n = len(srv.hits)
        again = CachedJudge(client(srv), ResponseCache(tmp_path))
        second = again.judge(reqs)
    assert n == 1 + 2 and len(srv.hits) == n, "the rerun asked the server again"
    assert (again.hits, again.misses) == (2, 0) and all(o.cached for o in second)
    assert [o.status for o in second] == [o.status for o in first] == ["ok", "malformed"]
    assert second[0].judgment == first[0].judgment


def test_cache_does_not_store_unavailable(tmp_path):
    with ChatServer({"car": ["500", "500", "ok"]}) as srv:
        judge = CachedJudge(client(srv, max_retries=1), ResponseCache(tmp_path))
        assert judge.judge([req_for(scene())])[0].status == "unavailable"
        assert len(ResponseCache(tmp_path)) == 0
        assert (
            CachedJudge(client(srv, max_retries=1), ResponseCache(tmp_path)).judge([req_for(scene())])[0].status == "ok"
        )


def test_cache_key_changes_with_crop_model_and_prompt(tmp_path, monkeypatch):
    img = scene()
    with ChatServer() as srv:
        CachedJudge(client(srv), ResponseCache(tmp_path)).judge([req_for(img)])
        CachedJudge(client(srv), ResponseCache(tmp_path)).judge([req_for(cv2.GaussianBlur(img, (0, 0), 1))])
        other = OpenAICompatJudge(srv.base_url, "another-model", timeout_s=2)
        CachedJudge(other, ResponseCache(tmp_path)).judge([req_for(img)])
        monkeypatch.setattr("refineany3d.curation.judges.cache.prompt_hash", lambda: "different")
        CachedJudge(client(srv), ResponseCache(tmp_path)).judge([req_for(img)])
    assert len(srv.hits) == 4


def test_cache_skips_a_torn_last_line(tmp_path):
    with ChatServer() as srv:
        CachedJudge(client(srv), ResponseCache(tmp_path)).judge([req_for(scene())])
    path = tmp_path / "responses.jsonl"
    path.write_text(path.read_text() + '{"key": "abc", "status": "o')
    cache = ResponseCache(tmp_path)
    assert len(cache) == 1 and cache.torn_lines == 1


# ------------------------------------------------------------------------- transformers backend


def test_transformers_backend_module_imports_without_loading_transformers():
    import subprocess
    import sys

    code = (
        "import sys; import refineany3d.curation.judges.transformers_local as t; "
        "import refineany3d.curation.semantic; print('transformers' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_transformers_backend_needs_a_checkpoint_folder(tmp_path):
    from refineany3d.curation.judges.transformers_local import TransformersJudge

    with pytest.raises(FileNotFoundError, match="config.json"):
        TransformersJudge(tmp_path / "nope")


QWEN_SPECIAL = [
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|image_pad|>",
    "<|video_pad|>",
]
QWEN_TEMPLATE = (
    "{% for m in messages %}<|im_start|>{{ m['role'] }}\n{% if m['content'] is string %}{{ m['content'] }}"
    "{% else %}{% for c in m['content'] %}{% if c['type'] == 'image' %}"
    "<|vision_start|><|image_pad|><|vision_end|>{% elif c['type'] == 'text' %}{{ c['text'] }}{% endif %}"
    "{% endfor %}{% endif %}<|im_end|>\n{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n"
    "{% endif %}"
)


def byte_level_tokenizer():
    """A Qwen-style byte-level tokenizer without merges (256 byte tokens + the 7 specials)."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    vocab = {s: i for i, s in enumerate(QWEN_SPECIAL)}
    for ch in sorted(pre_tokenizers.ByteLevel.alphabet()):
        vocab[ch] = len(vocab)
    tk = Tokenizer(models.BPE(vocab=vocab, merges=[]))
    tk.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=False)
    tk.decoder = decoders.ByteLevel()
    tk.add_special_tokens(QWEN_SPECIAL)
    return PreTrainedTokenizerFast(
        tokenizer_object=tk, eos_token="<|im_end|>", pad_token="<|endoftext|>", chat_template=QWEN_TEMPLATE
    )


def tiny_qwen3vl_config(tok):
    from transformers import Qwen3VLConfig

    ids = {k: tok.convert_tokens_to_ids(k) for k in QWEN_SPECIAL}
    return Qwen3VLConfig(
        text_config=dict(
            vocab_size=len(tok),
            hidden_size=64,
            intermediate_size=128,
            num_hidden_layers=2,
            num_attention_heads=4,
            num_key_value_heads=2,
            head_dim=16,
            rope_parameters={
                "rope_type": "default",
                "rope_theta": 5e6,
                "mrope_section": [2, 3, 3],
                "mrope_interleaved": True,
            },
        ),
        vision_config=dict(
            depth=2,
            hidden_size=32,
            intermediate_size=64,
            num_heads=2,
            patch_size=16,
            spatial_merge_size=2,
            temporal_patch_size=2,
            out_hidden_size=64,
            num_position_embeddings=576,
            deepstack_visual_indexes=[0, 1],
        ),
        image_token_id=ids["<|image_pad|>"],
        video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"],
        vision_end_token_id=ids["<|vision_end|>"],
        tie_word_embeddings=False,
    )


@pytest.fixture(scope="module")
def tiny_qwen3vl(tmp_path_factory):
    """A random 0.3 M-parameter Qwen3-VL checkpoint (byte-level tokenizer, Qwen3-VL image settings:
    patch 16, merge 2, mean/std 0.5) saved with save_pretrained, as a real one would be."""
    pytest.importorskip("transformers", reason="transformers is not installed (the VLM extras)")
    pytest.importorskip("torchvision", reason="torchvision is not installed (Qwen3VLProcessor needs it)")
    import torch
    from transformers import (
        Qwen2VLImageProcessor,
        Qwen3VLForConditionalGeneration,
        Qwen3VLProcessor,
        Qwen3VLVideoProcessor,
    )

    tok = byte_level_tokenizer()
    ip = Qwen2VLImageProcessor(
        patch_size=16,
        temporal_patch_size=2,
        merge_size=2,
        image_mean=[0.5] * 3,
        image_std=[0.5] * 3,
        size={"shortest_edge": 65536, "longest_edge": 16777216},
    )
    proc = Qwen3VLProcessor(
        image_processor=ip,
        tokenizer=tok,
        chat_template=QWEN_TEMPLATE,
        video_processor=Qwen3VLVideoProcessor(patch_size=16, temporal_patch_size=2, merge_size=2),
    )
    torch.manual_seed(0)
    model = Qwen3VLForConditionalGeneration(tiny_qwen3vl_config(tok))
    model.generation_config.eos_token_id = tok.convert_tokens_to_ids("<|im_end|>")
    folder = tmp_path_factory.mktemp("tiny_qwen3vl")
    model.save_pretrained(folder)
    proc.save_pretrained(folder)
    return folder


def test_transformers_backend_runs_a_real_qwen3vl_checkpoint(tiny_qwen3vl):
    """The whole local path (AutoProcessor, chat template, image processor, batched left-padded
    generate, decode, validation, seeded retry) on a random tiny model: its answers are noise, so
    every outcome must be a malformed reject carrying the raw text, never a made-up judgment."""
    from refineany3d.curation.judges.transformers_local import TransformersJudge

    judge = TransformersJudge(tiny_qwen3vl, device="cpu", batch_size=2, max_new_tokens=8, malformed_retries=1)
    img = scene()
    reqs = [req_for(img, category=c, ann_id=k) for k, c in enumerate(["car", "chair", "bus"])]
    outs = judge.judge(reqs)
    assert [o.ann_id for o in outs] == [0, 1, 2]
    assert all(o.status == "malformed" and o.attempts == 2 and "malformed after 2" in o.error for o in outs)
    assert judge.describe()["backend"] == "transformers-local" and judge.describe()["stand_in"] is False
    greedy = TransformersJudge(tiny_qwen3vl, device="cpu", batch_size=2, max_new_tokens=8, malformed_retries=0)
    first = greedy.judge(reqs[:2])
    assert [o.raw for o in first] == [o.raw for o in greedy.judge(reqs[:2])], "greedy decoding is deterministic"
    assert all(o.attempts == 1 for o in first)


def test_transformers_backend_through_the_stage_and_cache(tiny_qwen3vl, tmp_path):
    """backend=transformers via make_judge: answers are cached, a rerun generates nothing, and the
    tiny model's noise ends as malformed rejects (records in = kept + rejected)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from refineany3d.config import SemanticFilterConfig
    from refineany3d.curation.semantic import Outputs, run_semantic_filter

    cv2.imwrite(str(tmp_path / "a.png"), cv2.cvtColor(scene(), cv2.COLOR_RGB2BGR))
    box = [250.0, 180.0, 390.0, 300.0]
    rows = [
        {
            "ann_id": k,
            "dataset": "T",
            "image_root": str(tmp_path),
            "file_path": "a.png",
            "category_name": c,
            "bbox2D_tight": box,
            "bbox2D_proj": box,
        }
        for k, c in enumerate(["car", "chair"])
    ]
    pq.write_table(pa.Table.from_pylist(rows), tmp_path / "ann.parquet")
    cfg = SemanticFilterConfig(
        backend="transformers",
        checkpoint=str(tiny_qwen3vl),
        device="cpu",
        max_tokens=8,
        malformed_retries=0,
        concurrency=2,
        cache_dir=str(tmp_path / "cache"),
    )
    out = Outputs(*(tmp_path / n for n in ("j.parquet", "r.parquet", "m.json", "run.json", "ex.png")))
    first = run_semantic_filter(cfg, tmp_path / "ann.parquet", out, base=tmp_path, progress=False)
    second = run_semantic_filter(cfg, tmp_path / "ann.parquet", out, base=tmp_path, progress=False)
    assert (first["cache"], second["cache"]) == ({"hits": 0, "misses": 2}, {"hits": 2, "misses": 0})
    assert first["kept"] + first["rejected"] == 2
    reasons = pq.read_table(out.rejects).column("reason").to_pylist()
    assert len(reasons) == first["rejected"] and all(r.startswith("judge answer malformed") for r in reasons)
    run = json.loads(out.run.read_text())
    assert run["judge"]["backend"] == "transformers-local" and run["judge"]["model"] == str(tiny_qwen3vl)


def test_a_real_vlm_checkpoint_answers_with_valid_judgments(kitti_roots):
    """Opt-in: REFINEANY3D_VLM_CHECKPOINT=<folder of e.g. Qwen3-VL-8B-Instruct> judges two real
    KITTI crops; an instruct VLM must return schema-valid JSON for at least one of them."""
    import os
    from pathlib import Path

    ckpt = os.environ.get("REFINEANY3D_VLM_CHECKPOINT")
    if not ckpt:
        pytest.skip("set REFINEANY3D_VLM_CHECKPOINT to a local Qwen3-VL checkpoint folder to run this")
    pytest.importorskip("transformers", reason="transformers is not installed (the VLM extras)")
    from refineany3d.curation.judges.transformers_local import TransformersJudge
    from refineany3d.io import kitti_root_to_omni3d

    root = kitti_roots["pr653"]
    ds = kitti_root_to_omni3d(root)
    img = cv2.cvtColor(cv2.imread(str(Path(root) / ds.images[0]["file_path"])), cv2.COLOR_BGR2RGB)
    anns = [a for a in ds.annotations if a["image_id"] == ds.images[0]["id"]][:2]
    reqs = [req_for(img, box=tuple(a["bbox2D_tight"]), category=a["category_name"], ann_id=a["id"]) for a in anns]
    outs = TransformersJudge(ckpt, batch_size=2, max_new_tokens=300).judge(reqs)
    assert any(o.status == "ok" for o in outs), [o.raw for o in outs]
