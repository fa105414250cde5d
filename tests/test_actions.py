"""Action vocabulary and the perturbation schedule (paper tables)."""

import numpy as np
import pytest

from refineany3d.actions import (
    ACTION_TOKENS,
    ALL_ACTIONS,
    SLOTS,
    Action,
    Direction,
    Magnitude,
    action_line,
    parse_action_line,
    sample_ratio,
    target_action,
)


def test_six_tokens_seven_actions():
    assert ACTION_TOKENS == (
        "<depth_closer>",
        "<depth_ok>",
        "<depth_farther>",
        "<step_small>",
        "<step_medium>",
        "<step_large>",
    )
    assert len(ALL_ACTIONS) == 7 and [a.index for a in ALL_ACTIONS] == list(range(7))
    with pytest.raises(ValueError):
        Action(Direction.OK, Magnitude.SMALL)
    with pytest.raises(ValueError):
        Action(Direction.CLOSER)


def test_depth_delta_uses_bucket_midpoints():
    assert Action(Direction.CLOSER, Magnitude.SMALL).depth_delta(2.0) == pytest.approx(-0.40)
    assert Action(Direction.FARTHER, Magnitude.MEDIUM).depth_delta(2.0) == pytest.approx(1.10)
    assert Action(Direction.CLOSER, Magnitude.LARGE).depth_delta(1.0) == pytest.approx(-1.10)
    assert Action(Direction.OK).depth_delta(3.0) == 0.0


def test_action_line_roundtrip_and_errors():
    for a in ALL_ACTIONS:
        assert parse_action_line(f"Some reasoning.\n{action_line(a)}") == a
    assert action_line(ALL_ACTIONS[1]) == "Action: <depth_closer><step_medium>"
    with pytest.raises(ValueError):
        parse_action_line("no action here")
    with pytest.raises(ValueError):
        parse_action_line("Action: <depth_ok><step_small>")


def test_slots_sample_into_their_own_action():
    rng = np.random.default_rng(0)
    for slot in SLOTS:
        for _ in range(200):
            r = sample_ratio(slot, rng)
            assert slot.lo <= r <= slot.hi and target_action(r) == slot.action
    assert sample_ratio(SLOTS[6], rng) == 0.0
    assert target_action(0.0999) == ALL_ACTIONS[6] and target_action(0.10).tokens == "<depth_closer><step_small>"
    assert target_action(-0.30).tokens == "<depth_farther><step_medium>"
    assert target_action(1.5).tokens == "<depth_closer><step_large>"
