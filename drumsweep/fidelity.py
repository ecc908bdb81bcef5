"""Adaptive fidelity for regime maps: which runs to repeat on a finer setting.

Most points of a regime map lie far from a label boundary, where a cheap setting gives
the label of a converged one. A map can therefore run every point on two cheap
settings whose errors differ (a first- and a second-order scheme, say) and run again on
the fine setting only the points that :func:`escalate` picks: where the two cheap labels
differ, or where either run's metrics lie so close to a threshold of
:func:`drumsweep.analysis.regime` that a small error would change its label. The
policy is a pure function of the runs' metrics; docs/benchmarks.md (label_accuracy)
measures its label share and cost.
"""

from __future__ import annotations

from collections.abc import Mapping

from .analysis import regime


def near_threshold(count: int, penetration: float, count_margin: int = 0,
                   penetration_margin: float = 0.0) -> bool:
    """Whether the regime of a run changes if its streak count moves by up to
    ``count_margin`` or its penetration by up to ``penetration_margin``."""
    counts = range(max(0, count - count_margin), count + count_margin + 1)
    pens = (penetration - penetration_margin, penetration, penetration + penetration_margin)
    return len({regime(c, p) for c in counts for p in pens}) > 1


def escalate(a: Mapping, b: Mapping, count_margin: int = 0,
             penetration_margin: float = 0.0) -> bool:
    """Whether a point labelled by two cheap runs needs the fine setting.

    Parameters
    ----------
    a, b : the two cheap runs' ``regime``, ``count`` (streak count) and ``penetration``
        (streak penetration), as ``drumsweep.analysis.dataset_metrics`` gives them; a
        run that failed has regime "failed".
    count_margin, penetration_margin : how far from a threshold a metric must lie
        (:func:`near_threshold`).

    Returns
    -------
    True if the labels differ, a run failed, or either run is near a threshold.
    """
    if a["regime"] != b["regime"] or a["regime"] == "failed":
        return True
    return any(near_threshold(m["count"], m["penetration"], count_margin, penetration_margin)
               for m in (a, b))
