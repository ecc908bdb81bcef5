"""The adaptive-fidelity policy: which runs of a cheap setting go to the fine one."""

from drumsweep.analysis import REGIME_MIN_STREAKS, REGIME_WALL_PENETRATION, regime
from drumsweep.fidelity import escalate, near_threshold


def result(count, penetration):
    return {"regime": regime(count, penetration), "count": count, "penetration": penetration}


def test_near_threshold_is_where_a_small_error_changes_the_regime():
    pen = REGIME_WALL_PENETRATION
    many = REGIME_MIN_STREAKS + 3
    assert near_threshold(many, pen + 0.05, penetration_margin=0.1)  # could be partial
    assert not near_threshold(many, pen + 0.15, penetration_margin=0.1)
    assert not near_threshold(many, pen + 0.05)  # no margin: only the value itself counts
    assert near_threshold(REGIME_MIN_STREAKS - 1, pen + 0.1, count_margin=1)  # could be streaks
    assert near_threshold(0, 0.0, count_margin=1)  # none or partial
    assert not near_threshold(0, 0.0, penetration_margin=0.5)  # no streak has no penetration


def test_escalate_when_the_cheap_labels_differ_or_lie_near_a_threshold():
    far = result(REGIME_MIN_STREAKS + 4, 1.0)
    assert not escalate(far, far, 1, 0.1)
    assert escalate(far, result(0, 0.0))  # streaks against none
    near = result(REGIME_MIN_STREAKS + 4, REGIME_WALL_PENETRATION + 0.02)
    assert escalate(far, near, 0, 0.05) and not escalate(far, near, 0, 0.01)
    failed = {"regime": "failed", "count": -1, "penetration": float("nan")}
    assert escalate(failed, failed)
