"""The burns nobody corrects: the last slots' burns sized for the engine's execution errors.

The planner commands slot k + 1 from its prediction at slot k (``OnboardCycle``), so the
execution errors of the burns at the last two slots are never measured before the mission
ends, and a least-Δv plan tends to put its largest burn there. Given the engine's 1-σ
errors, ``uncorrected_burn_caps_kms`` bounds those burns so that a 2-σ error fits in the
margin the refinement leaves free, and ``within_caps`` turns a plan that breaks the bounds
into a solve's first guess; ``keep_tolerance`` is where a kept refined plan is replanned.
Used by ``orbit_planner.refine.search.refine_evaluated_plan``. Pure numpy.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from orbit_planner.refine.problem import RefineProblem, primer_kms

__all__ = ['FINAL_BURN_SIGMAS', 'UNCORRECTED_SLOTS', 'exec_error_sigma',
           'uncorrected_burn_caps_kms', 'keep_tolerance', 'within_caps', 'cut_to_caps']

#: The burns of the last slots are sized for an execution error of this many σ (about
#: 95 % of draws of one error).
FINAL_BURN_SIGMAS = 2.0
#: The planner commands slot k + 1 from its prediction at slot k (``OnboardCycle``), so the
#: execution errors of the last two slots' burns are never measured before the mission ends.
UNCORRECTED_SLOTS = 2
#: The probe of a slot without a burn: the fitness's rise per km/s of error is measured at
#: an error this burn would have (km/s).
_PROBE_KMS = 0.1


def exec_error_sigma(magnitude: float, pointing_deg: float) -> float:
    """The RMS of a burn's execution error as a fraction of |Δv|: a 1-σ magnitude error
    along it and a 1-σ tilt across it (``orbit_sim.execution.ExecutionError``)."""
    return math.hypot(magnitude, math.radians(pointing_deg))


def uncorrected_burn_caps_kms(problem: RefineProblem, dv_kms: NDArray[np.float64],
                              sigma: float, fitness_room: float) -> NDArray[np.float64]:
    """The largest |Δv| of a burn at each of the last ``UNCORRECTED_SLOTS`` slots so that
    its execution error of ``FINAL_BURN_SIGMAS``·``sigma``·|Δv| raises the final fitness by
    at most its share of ``fitness_room`` (room/√2: the two errors are independent, and
    both land in the final orbit also when the horizon has one slot left, the other burn
    being flown already). No later burn corrects those errors, and a least-Δv plan tends to put
    its largest burn last (measured: a 1000 m/s burn at the final slot with 2 % and 1°
    errors took a plan predicted at 0.0035 to 0.0189).

    Measured on plan ``dv_kms`` ``(n_slots, 3)``: the slot's burn (or a ``_PROBE_KMS`` one)
    is perturbed by that error along ±x, ±y, ±z and the end goal's fitness flown; the rise
    R for an error in any direction is bounded by the root sum square of the three axes'
    larger rises (the fitness is a weighted sum of |terms|), and scales with |Δv|. inf
    where σ = 0 or the goal does not depend on the slot's burn."""
    n_last = min(UNCORRECTED_SLOTS, problem.n_slots)
    caps = np.full(n_last, np.inf)
    if not sigma > 0:
        return caps
    dv = np.asarray(dv_kms, dtype=np.float64).reshape(problem.n_slots, 3)
    problem.set_defects(dv)                 # finite burns: the probes fly this plan's defects
    used = np.flatnonzero(np.linalg.norm(dv, axis=1) > 0)
    room = fitness_room / math.sqrt(UNCORRECTED_SLOTS)
    for j, slot in enumerate(range(problem.n_slots - n_last, problem.n_slots)):
        slots = np.union1d(used, [slot])
        col = int(np.searchsorted(slots, slot))
        size = max(float(np.linalg.norm(dv[slot])), _PROBE_KMS)
        probes = np.repeat(dv[slots][None], 7, axis=0)
        probes[1:, col] += FINAL_BURN_SIGMAS * sigma * size * np.vstack([np.eye(3), -np.eye(3)])
        r, v, _ = problem.fly(slots, probes)
        with np.errstate(invalid='ignore'):
            f = np.abs(problem.signed_terms(r, v)) @ problem.weights
            rise = float(np.sqrt(np.sum(np.maximum(np.maximum(f[1:4], f[4:]) - f[0], 0.0) ** 2)))
        if math.isfinite(rise) and rise > 0:
            caps[j] = room * size / rise
    return caps


def keep_tolerance(goal_tolerance: float, refine_margin: float) -> float:
    """The fitness a kept refined plan's prediction may reach before the planner replans:
    halfway into the margin the refinement left free (``refine_margin``), so the other half
    is left for the errors still to come (the tolerance itself without a margin)."""
    return goal_tolerance * (1.0 - 0.5 * refine_margin)


def cut_to_caps(plan: NDArray[np.float64], caps: NDArray[np.float64]) -> NDArray[np.float64]:
    """``plan`` ``(n_slots, 3)`` with its last ``caps.size`` burns cut to 99.9 % of their
    cap where they break it (a copy)."""
    out = np.array(plan, dtype=np.float64)
    n_last = caps.size
    mags = np.linalg.norm(out[-n_last:], axis=1)
    cut = np.where(mags > caps, 0.999 * caps / np.maximum(mags, 1e-12), 1.0)
    out[-n_last:] *= cut[:, None]
    return out


def within_caps(problem: RefineProblem, start: NDArray, caps: NDArray) -> NDArray | None:
    """A solve's guess from a plan ``start`` whose last burns break their caps: those burns
    cut to 99.9 % of their cap, and the Δv cut added where the plan's primer vector peaks
    before them, along it (where an added burn lowers Σ|Δv| most: Lawden; meaningful at a
    least-Δv plan), so the solve has a slot to move the excess to; that burn no larger than
    its slot's bound (``max_dv_kms``). None when the plan is within its caps."""
    n_last = caps.size
    mags = np.linalg.norm(start[-n_last:], axis=1)
    if not np.any(mags > caps) or problem.n_slots <= n_last:
        return None
    primer = primer_kms(problem, start)[:-n_last]
    norms = np.linalg.norm(primer, axis=1)
    guess = cut_to_caps(start, caps)
    excess = float(np.sum(mags - np.linalg.norm(guess[-n_last:], axis=1)))
    j = int(np.argmax(norms))
    if norms[j] > 0:
        guess[j] += excess * primer[j] / norms[j]
        size, bound = float(np.linalg.norm(guess[j])), 0.999 * float(problem.max_dv_kms[j])
        if size > bound:
            guess[j] *= bound / size
    return guess
