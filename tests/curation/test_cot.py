"""Stage `cot`: the validator, the template stand-ins, the draws, determinism, records balance, the
OpenAI-compatible backends against a real HTTP server on 127.0.0.1, the stage CLI and the flow.

The samples fixture has the columns of data/samples.parquet (docs/data_contracts.md): 9 slots per
annotation drawn with refineany3d.actions, a small JPEG crop per annotation under crops/00000/.
"""

from __future__ import annotations

import itertools
import json
import random
import re
import subprocess
import sys
import threading
import time
from dataclasses import replace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml

from refineany3d.actions import ALL_ACTIONS, SLOTS, Action, Direction, Magnitude, action_line, sample_ratio
from refineany3d.config import CotConfig, CotEndpointConfig
from refineany3d.curation import cot
from refineany3d.curation.cot import (
    FRAMINGS,
    CotSteps,
    CotTarget,
    compose_target_text,
    generate_cot,
    run_cot_stage,
    validate_cot,
)
from refineany3d.curation.cot.remote import BackendConfigError, BackendUnavailable
from refineany3d.curation.cot.templates import (
    DECISION,
    EVIDENCE,
    IDENTIFY,
    INTENSITY,
    RECALL,
    SIZE_RANGES,
    TemplateCaptioner,
    TemplateComposer,
    colour_name,
    noun_forms,
)
from refineany3d.geometry import Box3D, rotation_y
from refineany3d.render import CropTransform

REPO = Path(__file__).resolve().parents[2]
K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
CROP_PX = 64
CATS = ("car", "pedestrian", "chair", "cup", "sofa", "books", "misc")
COLOURS = {
    "car": (200, 20, 20),
    "pedestrian": (20, 20, 200),
    "chair": (120, 80, 30),
    "cup": (240, 240, 240),
    "sofa": (30, 160, 40),
    "books": (230, 200, 20),
    "misc": (10, 10, 10),
}


# ---------------------------------------------------------------------------------------------
# Fixtures
# ---------------------------------------------------------------------------------------------
def make_samples(root: Path, n_ann: int, cats=CATS, seed: int = 0) -> tuple[Path, Path]:
    """A samples.parquet of n_ann annotations x 9 slots, and the crops folder it refers to."""
    rng = np.random.default_rng(seed)
    crops = root / "crops"
    (crops / "00000").mkdir(parents=True, exist_ok=True)
    rows = []
    for a in range(n_ann):
        ann_id, cat = 1000 + a, cats[a % len(cats)]
        box = Box3D(
            [rng.uniform(-4, 4), rng.uniform(-0.5, 1.5), rng.uniform(6, 30)],
            rng.uniform(0.5, 4.0, 3),
            rotation_y(rng.uniform(-3, 3)),
        )
        img = np.full((CROP_PX, CROP_PX, 3), COLOURS[cat], np.uint8)
        cv2.imwrite(str(crops / "00000" / f"{ann_id}.jpg"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        uv = box.corners() @ K.T  # (8, 3)
        uv = uv[:, :2] / uv[:, 2:]
        crop = CropTransform.around_box([*uv.min(0), *uv.max(0)], size=CROP_PX).to_dict()
        for slot in SLOTS:
            r = sample_ratio(slot, rng)
            moved = box.shifted_depth(r * box.s_obj)
            rows.append(
                {
                    "sample_id": f"{ann_id}_{slot.index}",
                    "ann_id": ann_id,
                    "slot": slot.index,
                    "r": r,
                    "delta_z": r * box.s_obj,
                    "target_direction": int(slot.action.direction),
                    "target_magnitude": int(slot.action.magnitude),
                    "target_tokens": slot.action.tokens,
                    "center_cam": moved.center.tolist(),
                    "gt_center_cam": box.center.tolist(),
                    "dimensions": box.dims.tolist(),
                    "R_cam": box.R.reshape(9).tolist(),
                    "K": K.reshape(9).tolist(),
                    "crop_path": f"00000/{ann_id}.jpg",
                    **crop,
                    "category_name": cat,
                    "dataset": "SynthStreet" if a % 2 else "SynthIndoor",
                    "split": "train",
                }
            )
    path = root / "samples.parquet"
    pq.write_table(pa.Table.from_pylist(rows), path)
    return path, crops


@pytest.fixture
def samples(tmp_path: Path) -> tuple[Path, Path]:
    return make_samples(tmp_path, 14)


def target(action=ALL_ACTIONS[1], framing="size", category="chair", recall_skipped=False, **kw) -> CotTarget:
    noun, _ = noun_forms(category)
    fields = dict(
        sample_id="s1",
        ann_id=1,
        category=category,
        action=action,
        framing=framing,
        recall_skipped=recall_skipped,
        caption=f"a brown {noun} viewed slightly from above in a room",
        scene="indoor",
        viewpoint="viewed slightly from above",
    )
    return CotTarget(**(fields | kw))


def template_steps(t: CotTarget, seed: int = 0) -> CotSteps:
    return TemplateComposer().compose(t, 1, "", random.Random(seed))


def problems(steps: CotSteps, t: CotTarget, text: str | None = None) -> list[str]:
    return validate_cot(steps, compose_target_text(steps, t.action) if text is None else text, t)


GOOD = CotSteps(
    "The object in this crop is a brown chair viewed slightly from above in a room.",
    "Chairs typically measure around 40 to 60 cm wide and 80–110 cm tall.",
    "The wireframe is noticeably smaller than the outline of the chair.",
    "This indicates the box is too far from the camera, requiring a closer correction by a medium step.",
)


# ---------------------------------------------------------------------------------------------
# Validator
# ---------------------------------------------------------------------------------------------
def test_a_good_cot_validates():
    assert problems(GOOD, target()) == []


@pytest.mark.parametrize(
    "step, text, match",
    [
        ("evidence", "The wireframe is about 2 metres smaller than the outline of the chair.", "metric quantity"),
        ("evidence", "The wireframe looks 30cm smaller than the outline of the chair.", "metric quantity"),
        (
            "decision",
            "The box is too far from the camera, so move it closer by half a metre, a medium step.",
            "metric quantity 'half a metre'",
        ),
        ("decision", "The box is too far by two feet; it needs a medium step closer.", "metric quantity 'two feet'"),
        ("identify", "I can see a brown chair about 5 m from the camera.", "metric quantity '5 m'"),
        ("evidence", "The wireframe is 2 times smaller than the outline of the chair.", "a number in the evidence"),
        ("recall", "Chairs are 40 to 60 cm wide.", "no approximate wording"),
        ("recall", "Chairs typically span around 43.7 cm wide.", "too precise"),
        ("recall", "Chairs are typically compact furniture.", "no approximate size range"),
    ],
)
def test_validator_catches_units_and_imprecise_recall(step, text, match):
    bad = replace(GOOD, **{step: text})
    found = problems(bad, target())
    assert any(match in p for p in found), found


def test_units_are_allowed_only_in_recall():
    assert problems(GOOD, target()) == []  # GOOD's recall has "40 to 60 cm"
    moved = replace(GOOD, recall="", evidence=GOOD.evidence + " " + GOOD.recall)
    assert any("metric quantity" in p and "evidence" in p for p in problems(moved, target(recall_skipped=True)))


@pytest.mark.parametrize(
    "framing, evidence, match",
    [
        (
            "size",
            "The wireframe is smaller, and the chair protrudes in front of it.",
            "enclosure vocabulary 'protrudes'",
        ),
        ("size", "The wireframe fails to enclose the chair.", "enclosure vocabulary 'enclose'"),
        ("enclosure", "The near surface of the chair sticks out; the box is smaller.", "size vocabulary 'smaller'"),
        ("enclosure", "The wireframe's scale is off and the chair pokes out of it.", "size vocabulary 'scale'"),
        (
            "enclosure",
            "The wireframe does not line up with the chair.",
            "enclosure-only evidence uses no enclosure cue",
        ),
        ("size", "The wireframe does not line up with the chair.", "size-only evidence uses no size cue"),
        ("mixed", "The wireframe is noticeably smaller than the chair.", "mixed evidence must use both"),
    ],
)
def test_validator_catches_framing_vocabulary(framing, evidence, match):
    found = problems(replace(GOOD, evidence=evidence), target(framing=framing))
    assert any(match in p for p in found), found


def test_framing_vocabulary_is_checked_in_every_step():
    found = problems(replace(GOOD, identify="I can see a brown chair inside a room."), target(framing="size"))
    assert any("enclosure vocabulary 'inside'" in p for p in found), found


@pytest.mark.parametrize(
    "text, match",
    [
        (GOOD.prose(), "no Action line"),
        (GOOD.prose() + "\nAction: <depth_farther><step_medium>", "is not the canonical"),
        (GOOD.prose() + "\nAction: <depth_closer>", "is not the canonical"),
        (GOOD.prose() + "\nAction: <depth_closer><step_medium>\nThanks.", "is not the canonical"),
        (GOOD.prose() + "\nAction: <depth_closer><step_small>\nAction: <depth_closer><step_medium>", "2 Action lines"),
    ],
)
def test_validator_catches_missing_or_wrong_action_line(text, match):
    found = problems(GOOD, target(), text)
    assert any(match in p for p in found), found


def test_ok_action_line_carries_depth_ok_alone():
    ok = target(action=ALL_ACTIONS[6])
    steps = replace(
        GOOD,
        evidence="The projected box and the chair have the same apparent size.",
        decision="The box sits at the correct depth and should stay where it is.",
    )
    assert problems(steps, ok) == []
    found = problems(steps, ok, steps.prose() + "\nAction: <depth_ok><step_small>")
    assert any("not the canonical 'Action: <depth_ok>'" in p for p in found), found
    found = problems(replace(steps, evidence=steps.evidence + " <depth_ok>"), ok)
    assert any("action token" in p for p in found), found


@pytest.mark.parametrize(
    "action, decision, match",
    [
        (
            ALL_ACTIONS[1],
            "The box is too close to the camera and should move farther by a medium step.",
            "states farther, the target is closer",
        ),
        (
            ALL_ACTIONS[1],
            "The box is too far from the camera and needs a large step closer.",
            "states large, the target step is medium",
        ),
        (ALL_ACTIONS[1], "The box is too far from the camera and should move closer.", "states no step size"),
        (ALL_ACTIONS[4], "The box is at the right depth; it needs no correction.", "states ok, the target is farther"),
        (
            ALL_ACTIONS[6],
            "The box is at the right depth, but a small step closer would help.",
            "states closer/ok, the target is ok",
        ),
        (ALL_ACTIONS[6], "The box is at the right depth; apply a small step.", "states small, the target step is none"),
        (ALL_ACTIONS[2], "The depth looks fine.", "states no direction"),
    ],
)
def test_validator_catches_decisions_contradicting_the_target(action, decision, match):
    t = target(action=action, framing="size")
    found = problems(replace(GOOD, decision=decision), t)
    assert any(match in p for p in found), found


def test_negated_directions_do_not_count():
    ok = target(action=ALL_ACTIONS[6])
    steps = replace(
        GOOD,
        evidence="The wireframe is neither larger nor smaller than the chair.",
        decision="The box is neither too close nor too far, so no correction is needed.",
    )
    assert problems(steps, ok) == []
    far = replace(GOOD, decision="The box is not at the right depth: it is too far, so a medium step closer.")
    assert problems(far, target()) == []


def test_structure_rules():
    found = problems(GOOD, target(recall_skipped=True))
    assert any("recall is skipped" in p for p in found), found
    found = problems(replace(GOOD, recall=""), target())
    assert any("the recall step is empty" in p for p in found), found
    found = problems(replace(GOOD, identify="I can see a piece of furniture."), target())
    assert any("does not name the object" in p for p in found), found


# ---------------------------------------------------------------------------------------------
# Template stand-ins
# ---------------------------------------------------------------------------------------------
def test_template_outputs_validate_for_every_action_framing_category():
    cats = sorted(SIZE_RANGES) + ["misc", "dontcare"]
    comp, n = TemplateComposer(), 0
    for action, framing, cat in itertools.product(ALL_ACTIONS, FRAMINGS, cats):
        for skipped in (False, True):
            t = target(action=action, framing=framing, category=cat, recall_skipped=skipped or not comp.can_recall(cat))
            for seed in range(2):
                steps = comp.compose(t, 1, "", random.Random(f"{action.tokens}{framing}{cat}{skipped}{seed}"))
                assert problems(steps, t) == [], (t, steps)
                n += 1
    assert n == 7 * 3 * len(cats) * 4


def test_template_phrase_banks_have_at_least_four_phrasings_per_cell():
    assert len(IDENTIFY) >= 4 and len(RECALL) >= 4
    assert all(len(v) >= 4 for v in EVIDENCE.values()) and all(len(v) >= 4 for v in DECISION.values())
    assert all(len(v) >= 4 for v in INTENSITY.values())
    comp = TemplateComposer()
    for action, framing in itertools.product(ALL_ACTIONS, FRAMINGS):
        outs = [comp.compose(target(action=action, framing=framing), 1, "", random.Random(s)) for s in range(60)]
        for step in ("identify", "recall", "evidence", "decision"):
            assert len({getattr(o, step) for o in outs}) >= 4, (action, framing, step)


def test_recall_is_generic_per_category_never_the_gt():
    # CotTarget carries no box at all; the ranges come from the table, with <= 2 significant digits.
    assert not any(f in CotTarget.__dataclass_fields__ for f in ("dimensions", "center_cam", "depth"))
    for entries in SIZE_RANGES.values():
        for lo, hi, unit, _ in entries:
            assert float(lo) < float(hi) and unit in ("m", "cm")
            assert cot.significant_digits(lo) <= 2 and cot.significant_digits(hi) <= 2
    steps = template_steps(target(category="car", recall_skipped=False), seed=3)
    assert re.search(r"\b4\b.*\b5\b", steps.recall) or re.search(r"1\.4.*1\.7", steps.recall), steps.recall


def test_template_captioner_names_colour_viewpoint_scene(samples):
    path, crops = samples
    row = cot.table_rows(pq.read_table(path))[0]  # ann 1000: a red car in "SynthIndoor" (scene from the dataset name)
    req = cot.caption_request(row, crops)
    cap = TemplateCaptioner().caption(req, 1, "")
    assert cap.startswith("a red car viewed from "), cap
    assert cot.validate_caption(cap) == []
    assert colour_name((240, 240, 240)) == "white" and colour_name((20, 20, 200)) == "blue"
    assert colour_name((120, 80, 30)) == "brown" and colour_name((10, 10, 10)) == "black"
    missing = replace(req, crop_path=crops / "nope.jpg")
    with pytest.raises(cot.CaptionUnavailable, match="nope.jpg"):
        TemplateCaptioner().caption(missing, 1, "")


def test_viewpoint_and_scene_hints():
    R = rotation_y(0.0)  # heading +x
    assert cot.viewpoint(np.array([0.0, 3.0, 5.0]), R, "chair") == "viewed from above"
    assert cot.viewpoint(np.array([0.0, 0.0, 9.0]), R, "chair") == "seen at eye level"
    away = rotation_y(-np.pi / 2)  # local +x -> camera +z: the car drives away, its back is visible
    assert cot.viewpoint(np.array([0.0, 1.0, 10.0]), away, "car").startswith("viewed from behind")
    assert cot.viewpoint(np.array([0.0, 1.0, 10.0]), rotation_y(np.pi / 2), "car").startswith("viewed from the front")
    assert cot.scene_regime("KITTI", "car") == "street" and cot.scene_regime("SUNRGBD", "chair") == "indoor"
    assert cot.scene_regime("Objectron", "cup") == "tabletop" and cot.scene_regime("Mystery", "bus") == "street"


# ---------------------------------------------------------------------------------------------
# Draws, determinism, records balance, stats
# ---------------------------------------------------------------------------------------------
def test_framing_weights_and_recall_skip_rate_on_a_few_thousand_samples(tmp_path):
    path, crops = make_samples(tmp_path, 400, cats=("car", "chair", "cup", "sofa"))
    res = generate_cot(pq.read_table(path), CotConfig(), TemplateCaptioner(), TemplateComposer(), crops, progress=False)
    s = res.stats
    assert s["records_in"] == 3600 and s["kept"] == 3600, s["reject_reasons"]
    for name, w in CotConfig().framing_weights.items():
        assert abs(s["framing_shares"][name] - w) < 0.035, s["framing_shares"]
    assert abs(s["recall_skip_rate"] - 0.3) < 0.03, s["recall_skip_rate"]
    assert s["action_counts"]["<depth_ok>"] == 1200 and s["action_counts"]["<depth_closer><step_small>"] == 400
    assert s["composer_is_standin"] and s["composer_backend"] == "template-standin"
    assert s["distinct_cot_ratio"] > 0.95
    serial = generate_cot(
        pq.read_table(path).slice(0, 900),
        CotConfig(workers=1),
        TemplateCaptioner(),
        TemplateComposer(),
        crops,
        progress=False,
    )
    assert serial.kept.equals(res.kept.slice(0, 900))  # the process pool (400 annotations) changes nothing
    # other weights are honoured too
    cfg = CotConfig(framing_weights={"size": 0.0, "enclosure": 0.5, "mixed": 0.5}, recall_skip=1.0)
    s2 = generate_cot(
        pq.read_table(path).slice(0, 900), cfg, TemplateCaptioner(), TemplateComposer(), crops, progress=False
    ).stats
    assert s2["framing_shares"]["size"] == 0.0 and s2["recall_skip_rate"] == 1.0


def test_deterministic_and_independent_of_row_order(samples):
    path, crops = samples
    table = pq.read_table(path)
    run = lambda t, cfg=CotConfig(): generate_cot(
        t,
        cfg,
        TemplateCaptioner(),
        TemplateComposer(),
        crops,  # noqa: E731
        progress=False,
    ).kept
    a, b = run(table), run(table)
    assert a.equals(b)
    shuffled = run(table.take(pa.array(np.random.default_rng(1).permutation(table.num_rows))))
    by_id = {r["sample_id"]: r for r in shuffled.to_pylist()}
    assert all(by_id[r["sample_id"]] == r for r in a.to_pylist())
    other = run(table, CotConfig(seed=7)).column("cot_text").to_pylist()
    assert sum(x != y for x, y in zip(other, a.column("cot_text").to_pylist())) > table.num_rows // 2


def test_records_in_equal_kept_plus_rejected_with_reasons(tmp_path):
    path, crops = make_samples(tmp_path, 6)
    rows = pq.read_table(path).to_pylist()
    rows[0]["target_tokens"] = "<depth_ok>"  # disagrees with direction/magnitude
    rows[1]["target_direction"] = 2  # not a direction
    rows[2]["r"] = 0.05  # r says ok, the target says closer/large
    rows[4]["target_magnitude"] = 1  # slot 4 is farther/medium: fine -> kept
    for r in rows:
        if r["ann_id"] == 1002:
            r["crop_path"] = "00000/missing.jpg"  # the whole annotation loses its caption
    table = pa.Table.from_pylist(rows)
    res = generate_cot(table, CotConfig(), TemplateCaptioner(), TemplateComposer(), crops, progress=False)
    assert res.kept.num_rows + res.rejects.num_rows == table.num_rows == 54
    reasons = {r["sample_id"]: r["reason"] for r in res.rejects.to_pylist()}
    assert "disagree with direction/magnitude" in reasons["1000_0"]
    assert "invalid target direction" in reasons["1000_1"]
    assert "disagrees with r" in reasons["1000_2"]
    assert all(
        "caption unavailable" in reasons[f"1002_{k}"] and "missing.jpg" in reasons[f"1002_{k}"] for k in range(9)
    )
    assert len(reasons) == 12 and set(res.rejects.column("stage").to_pylist()) == {"cot"}
    assert res.stats["records_balance_ok"] and res.stats["rejected"] == 12


class FlakyComposer(TemplateComposer):
    """Writes an invalid CoT on the first `bad` attempts of every sample (then the template)."""

    def __init__(self, bad: int) -> None:
        self.bad, self.feedback = bad, []

    def compose(self, t, attempt, feedback, rng):
        self.feedback.append(feedback)
        steps = super().compose(t, attempt, feedback, rng)
        return replace(steps, evidence=steps.evidence + " It is about 3 metres off.") if attempt <= self.bad else steps


def test_invalid_cot_is_regenerated_then_rejected(samples):
    path, crops = samples
    table = pq.read_table(path).slice(0, 9)
    comp = FlakyComposer(bad=2)
    res = generate_cot(table, CotConfig(max_attempts=3), TemplateCaptioner(), comp, crops, progress=False)
    assert res.kept.num_rows == 9 and set(res.kept.column("attempts").to_pylist()) == {3}
    assert any("metric quantity" in f for f in comp.feedback)
    res = generate_cot(
        table, CotConfig(max_attempts=2), TemplateCaptioner(), FlakyComposer(bad=2), crops, progress=False
    )
    assert res.kept.num_rows == 0 and res.rejects.num_rows == 9
    assert all(
        r.startswith("invalid CoT after 2 attempts: metric quantity") for r in res.rejects.column("reason").to_pylist()
    )


def test_output_columns_and_target_text(samples):
    path, crops = samples
    kept = generate_cot(
        pq.read_table(path), CotConfig(), TemplateCaptioner(), TemplateComposer(), crops, progress=False
    ).kept
    for col in (
        "sample_id",
        "ann_id",
        "framing",
        "recall_skipped",
        "caption",
        "cot_text",
        "action_line",
        "target_text",
        "captioner_backend",
        "composer_backend",
        "attempts",
    ):
        assert col in kept.column_names
    for r in kept.to_pylist():
        assert r["target_text"] == r["cot_text"] + "\n" + r["action_line"]
        assert r["captioner_backend"] == "template-standin-captioner"
        if r["sample_id"].endswith("_6"):
            assert r["action_line"] == action_line(ALL_ACTIONS[6]) == "Action: <depth_ok>"
        if r["ann_id"] % 7 == 6 and r["sample_id"].startswith("1006"):  # misc: no world knowledge
            assert r["recall_skipped"] and not r["recall_available"] and r["recall"] == ""


def test_stage_cli_writes_all_outputs(samples, tmp_path):
    path, crops = samples
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"cot": {"seed": 3}}))
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "stages.cot",
        "--params",
        str(params),
        "--samples",
        str(path),
        "--crops",
        str(crops),
        "--out",
        str(out / "cot.parquet"),
        "--rejects",
        str(out / "rejects_cot.parquet"),
        "--metrics",
        str(out / "cot_stats.json"),
        "--run",
        str(out / "cot_run.json"),
        "--cache",
        str(out / "cache"),
    ]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "cot: 126 samples -> 126 CoTs, 0 rejected [template-standin-captioner + template-standin]" in proc.stdout
    assert pq.read_table(out / "cot.parquet").num_rows == 126
    assert pq.read_table(out / "rejects_cot.parquet").schema.names == [
        "stage",
        "ann_id",
        "sample_id",
        "record",
        "reason",
    ]
    run = json.loads((out / "cot_run.json").read_text())
    assert run["params"]["seed"] == 3 and run["composer"]["is_standin"] and len(run["composer"]["templates_hash"]) == 64
    assert run["git_sha"]
    stats = json.loads((out / "cot_stats.json").read_text())
    assert stats["records_balance_ok"] and stats["captioner_is_standin"]


# ---------------------------------------------------------------------------------------------
# OpenAI-compatible backends against a real HTTP server
# ---------------------------------------------------------------------------------------------
SAMPLE_LINE = re.compile(r"^Sample: (\{.*\})$", re.MULTILINE)
CAPTION_CAT = re.compile(r"centred on an? (.+?)\. In one")


class FakeChatServer:
    """ThreadingHTTPServer on 127.0.0.1 speaking chat-completions: captions for image requests, a
    template-written JSON CoT for composer requests. `script[sample_id]` lists what successive
    composer hits of that sample get: "ok", "500", "sleep" (answer after sleep_s), "bad" (a CoT with
    a metric distance), "400"; the last entry repeats."""

    def __init__(self, script=None, caption_script=None, sleep_s: float = 1.0) -> None:
        self.script = {k: list(v) for k, v in (script or {}).items()}
        self.caption_script = list(caption_script or ["ok"])
        self.sleep_s, self.hits, self.lock = sleep_s, [], threading.Lock()
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), self._handler())
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.httpd.shutdown()
        self.httpd.server_close()

    def next_action(self, key: str) -> str:
        with self.lock:
            actions = self.caption_script if key == "caption" else self.script.setdefault(key, ["ok"])
            return actions.pop(0) if len(actions) > 1 else actions[0]

    def answer(self, body: dict) -> tuple[str, str, str]:
        """(kind, key, answer text) of a request body."""
        user = body["messages"][-1]["content"]
        if isinstance(user, list):  # the captioner: image + text
            text = next(p["text"] for p in user if p["type"] == "text")
            cat = CAPTION_CAT.search(text).group(1)
            return "caption", "caption", f"A red {noun_forms(cat)[0]} seen from behind on a street."
        meta = json.loads(SAMPLE_LINE.search(user).group(1))
        d, m = Direction[meta["direction"].upper()], Magnitude[meta["magnitude"].upper()]
        t = CotTarget(
            meta["sample_id"],
            0,
            meta["category"],
            Action(d, m),
            meta["framing"],
            meta["recall"] == "skip",
            meta["caption"],
            meta["scene"],
            meta["viewpoint"],
        )
        steps = TemplateComposer().compose(t, 1, "", random.Random(meta["sample_id"]))
        ans = {k: getattr(steps, k) for k in ("identify", "recall", "evidence", "decision")}
        return "compose", meta["sample_id"], "```json\n" + json.dumps(ans) + "\n```"

    def _handler(self):
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                kind, key, text = server.answer(body)
                action = server.next_action(key)
                with server.lock:
                    server.hits.append(
                        {
                            "kind": kind,
                            "key": key,
                            "action": action,
                            "body": body,
                            "auth": self.headers.get("Authorization"),
                            "path": self.path,
                        }
                    )
                if action == "sleep":
                    time.sleep(server.sleep_s)
                if action in ("500", "400"):
                    return self.reply(int(action), {"error": "scripted"})
                if action == "bad":
                    obj = json.loads(text.strip("`").removeprefix("json"))
                    obj["evidence"] += " The box is roughly 2 metres off."
                    text = json.dumps(obj)
                self.reply(200, {"choices": [{"message": {"role": "assistant", "content": text}}]})

            def reply(self, status, obj):
                data = json.dumps(obj).encode()
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client timed out and left

        return Handler

    def count(self, kind=None, key=None) -> int:
        return sum((kind is None or h["kind"] == kind) and (key is None or h["key"] == key) for h in self.hits)


def openai_cfg(url: str, **kw) -> CotConfig:
    ep = dict(base_url=url, api_key_env="COT_TEST_KEY", timeout_s=0.4, max_retries=2, backoff_s=0.01)
    return CotConfig(
        backend="openai",
        captioner=CotEndpointConfig(model="test-vlm", **ep),
        composer=CotEndpointConfig(model="test-llm", **ep),
        **kw,
    )


def run_stage(cfg: CotConfig, samples_path: Path, crops: Path, out: Path, cache: Path | None = None) -> dict:
    paths = [out / n for n in ("cot.parquet", "rejects_cot.parquet", "cot_stats.json", "cot_run.json")]
    return run_cot_stage(cfg, samples_path, *paths, cache_dir=cache or out / "cache", crop_root=crops, progress=False)


def test_openai_backends_retry_regenerate_reject_and_cache(tmp_path, monkeypatch):
    path, crops = make_samples(tmp_path, 2, cats=("car", "chair"))  # 18 samples, 2 crops
    monkeypatch.setenv("COT_TEST_KEY", "sk-test-secret-1234")
    script = {"1000_1": ["500", "ok"], "1000_4": ["sleep", "ok"], "1001_6": ["bad"]}
    out = tmp_path / "out"
    with FakeChatServer(script, sleep_s=1.2) as srv:
        stats = run_stage(openai_cfg(srv.base_url, max_attempts=3, concurrency=3), path, crops, out)
        first = srv.count()
        kept, rej = pq.read_table(out / "cot.parquet"), pq.read_table(out / "rejects_cot.parquet")
        assert kept.num_rows + rej.num_rows == 18 and rej.num_rows == 1
        assert rej.column("sample_id").to_pylist() == ["1001_6"]
        assert rej.column("reason")[0].as_py().startswith("invalid CoT after 3 attempts: metric quantity")
        # the bad sample was composed 3 times, the last two prompts carry the validator's reason
        bad = [h for h in srv.hits if h["key"] == "1001_6"]
        assert len(bad) == 3 and "previous answer was rejected" in bad[2]["body"]["messages"][-1]["content"]
        assert srv.count("compose", "1000_1") == 2 and srv.count("compose", "1000_4") == 2  # 500 / timeout retried
        assert srv.count("caption") == 2  # one caption per crop, not per sample
        assert first == 2 + 18 + 1 + 1 + 2
        assert stats["requests"]["composer"]["requests"] == 22 and stats["requests"]["captioner"]["requests"] == 2
        # requests: the crop as a base64 data URL; bearer key; no GT dimensions or depth in any prompt
        cap = next(h for h in srv.hits if h["kind"] == "caption")
        url = cap["body"]["messages"][-1]["content"][0]["image_url"]["url"]
        assert url.startswith("data:image/jpeg;base64,") and len(url) > 100
        assert all(h["auth"] == "Bearer sk-test-secret-1234" and h["path"] == "/v1/chat/completions" for h in srv.hits)
        row = pq.read_table(path).to_pylist()[0]
        composer_text = " ".join(h["body"]["messages"][-1]["content"] for h in srv.hits if h["kind"] == "compose")
        assert not any(f"{v:.3f}"[:5] in composer_text for v in row["dimensions"] + row["gt_center_cam"][2:])
        assert kept.column("composer_backend")[0].as_py() == "openai:test-llm"
        assert kept.column("caption")[0].as_py() == "a red car seen from behind on a street"
        # the key is never written anywhere
        for f in out.rglob("*"):
            if f.is_file():
                assert b"sk-test-secret-1234" not in f.read_bytes(), f
        run = json.loads((out / "cot_run.json").read_text())
        assert run["composer"]["api_key_set"] and len(run["composer"]["prompt_hash"]) == 64
        # a rerun asks nothing twice and gives the same table
        stats2 = run_stage(
            openai_cfg(srv.base_url, max_attempts=3, concurrency=3), path, crops, tmp_path / "out2", cache=out / "cache"
        )
        assert srv.count() == first
        assert stats2["requests"]["composer"] == {"backend": "openai:test-llm", "requests": 0, "cache_hits": 20}
        assert stats2["requests"]["captioner"]["requests"] == 0
    assert pq.read_table(tmp_path / "out2" / "cot.parquet").equals(kept)


def test_openai_backend_unavailable_and_config_errors(tmp_path):
    path, crops = make_samples(tmp_path, 1, cats=("car",))
    with FakeChatServer(caption_script=["500"]) as srv:
        with pytest.raises(BackendUnavailable, match="no answer after 3 tries, last: HTTP 500"):
            run_stage(openai_cfg(srv.base_url), path, crops, tmp_path / "a")
        assert srv.count("caption") == 3
    with FakeChatServer(caption_script=["sleep"], sleep_s=0.8) as srv:
        with pytest.raises(BackendUnavailable, match="timeout"):
            run_stage(openai_cfg(srv.base_url), path, crops, tmp_path / "b")
    with FakeChatServer(caption_script=["400"]) as srv:
        with pytest.raises(BackendConfigError, match="HTTP 400"):
            run_stage(openai_cfg(srv.base_url), path, crops, tmp_path / "c")
        assert srv.count("caption") == 1
    assert not (tmp_path / "a" / "cot.parquet").exists()  # nothing half-written


# ---------------------------------------------------------------------------------------------
# Config and the Prefect flow
# ---------------------------------------------------------------------------------------------
def test_cot_config_validation():
    with pytest.raises(ValueError, match="sum to 1"):
        CotConfig(framing_weights={"size": 0.5, "enclosure": 0.4, "mixed": 0.2})
    with pytest.raises(ValueError, match="exactly size/enclosure/mixed"):
        CotConfig(framing_weights={"size": 0.5, "enclosure": 0.5})
    with pytest.raises(ValueError, match="backend"):
        CotConfig(backend="gpt")
    with pytest.raises(ValueError, match="recall_skip"):
        CotConfig(recall_skip=1.5)
    with pytest.raises(ValueError, match="http"):
        CotEndpointConfig(base_url="localhost:8000")


@pytest.mark.slow
def test_flow_shards_give_the_stage_output(samples, tmp_path):
    from dataclasses import asdict

    from flows.cot import cot_flow

    path, crops = samples
    ref = tmp_path / "ref"
    run_stage(CotConfig(), path, crops, ref)
    out = tmp_path / "flow"
    stats = cot_flow(
        str(path),
        str(crops),
        str(out / "cot.parquet"),
        str(out / "rejects.parquet"),
        str(out / "stats.json"),
        str(out / "run.json"),
        asdict(CotConfig()),
        shards=3,
        shard_dir=str(out / "shards"),
        cache_dir=None,
        workers=2,
    )
    assert stats["records_in"] == 126 and stats["shards"] == 3
    assert pq.read_table(out / "cot.parquet").equals(pq.read_table(ref / "cot.parquet"))
