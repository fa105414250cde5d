"""Generated-CoT quality (refineany3d.vlm.cot_quality): template CoTs pass, looping text and a CoT
that contradicts its Action line do not."""

from __future__ import annotations

import pytest

from refineany3d.actions import Action, Direction, Magnitude
from refineany3d.vlm.cot_quality import cot_body, cot_quality, is_repetitive, validator_problems

FARTHER = Action(Direction.FARTHER, Magnitude.MEDIUM)
CLOSER = Action(Direction.CLOSER, Magnitude.SMALL)
MIXED = (  # a mixed-framing CoT of the template composer: two evidence sentences, recall skipped
    "The target object is a dark grey car viewed from behind in street traffic. The box wraps the car "
    "noticeably loosely, with unused space around the object. Likewise, the wireframe is clearly larger than "
    "the outline of the car. So the box sits too near the camera and should move farther away by a moderate step."
    "\nAction: <depth_farther><step_medium>"
)
WITH_RECALL = (
    "Here the object of interest is a yellow bus by the roadside. As a rule of thumb, buses are some 10 to 13 "
    "metres long and 3-3.5 meters tall. Compared with the bus, the projected box looks marginally smaller. "
    "Hence the box lies too far from the camera and needs a minor move toward the camera."
    "\nAction: <depth_closer><step_small>"
)
LOOPING = "The target the box is a the box is a the box is a the box is a<depth_closer><step_small>"


def test_template_cots_pass_the_validator_and_agree_with_their_action():
    q = cot_quality([MIXED, WITH_RECALL], [FARTHER, CLOSER], ["car", "bus"])
    assert q["validator_pass_rate"] == 1.0 and q["agreement_rate"] == 1.0 and q["repetitive_share"] == 0.0
    assert q["distinct_sentence_share"] == 1.0


def test_a_looping_answer_is_repetitive_and_fails():
    q = cot_quality([LOOPING, LOOPING], [CLOSER, CLOSER], ["car", "car"])
    assert q["repetitive_share"] == 1.0 and q["validator_pass_rate"] == 0.0 and q["agreement_rate"] == 0.0
    assert q["distinct_sentence_share"] == pytest.approx(0.5)  # the same one sentence twice


def test_a_cot_that_contradicts_its_action_line_disagrees_and_names_the_rule():
    assert cot_quality([MIXED], [CLOSER], ["car"])["agreement_rate"] == 0.0
    problems = validator_problems(cot_body(MIXED), CLOSER, "car")
    assert any("the decision states farther, the target is closer" in p for p in problems)


def test_the_body_stops_at_the_action_line_and_units_outside_recall_fail():
    assert cot_body(MIXED).endswith("moderate step.") and "Action" not in cot_body(MIXED)
    assert not is_repetitive(cot_body(WITH_RECALL))
    bad = WITH_RECALL.replace("looks marginally smaller", "looks 2 m smaller")
    assert any("evidence" in p for p in validator_problems(cot_body(bad), CLOSER, "bus"))
