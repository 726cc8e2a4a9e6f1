"""The indices engineers check after a crossing, and their limits (named and cited).

The indices and limits live in one module, :mod:`vbi_core.assessment` (numpy;
scipy.fft for the transforms), which a single run's ``summary.json`` ``assessment`` block uses too; this
module re-exports them for campaigns and adds the user limits of a campaign
file (:func:`limits_for`).  The definitions, codes and clauses are written down
in :mod:`vbi_core.assessment` and docs/campaigns.md.
"""

from __future__ import annotations

from vbi_core.assessment import (  # noqa: F401  (re-exported)
    COMFORT_LEVELS,
    INDEX_FIELDS,
    LIMITS,
    SPERLING_GRADES,
    AssessmentSink,
    G,
    Limit,
    assess,
    comfort_level,
    crossing_indices,
    deck_cutoff_hz,
    distinct_vertical_frequencies,
    exceedance_flags,
    lowpass_fft,
    sperling_from_history,
    sperling_grade,
    sperling_index,
    sperling_weighting,
    twist_limit_mm,
)

__all__ = [
    "Limit", "LIMITS", "limits_for", "sperling_weighting", "sperling_index", "sperling_from_history",
    "deck_cutoff_hz", "lowpass_fft", "comfort_level", "sperling_grade", "crossing_indices", "exceedance_flags",
    "AssessmentSink", "assess", "twist_limit_mm",
]


def limits_for(user_limits=()) -> tuple[Limit, ...]:
    extra = tuple(Limit(u.name, u.column, float(u.value), u.unit, u.description or u.name, u.source) for u in user_limits)
    names = [lim.name for lim in LIMITS + extra]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        from .spec import CampaignError

        raise CampaignError(f"limit names must be unique; repeated: {', '.join(sorted(dup))}")
    return LIMITS + extra
