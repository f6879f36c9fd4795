"""The sweep primitives shared by the heading sweep and the wall sweep.

A sweep integrates fans of rays (trajectories from neighbouring initial conditions) on a time
grid and looks between neighbouring rays for the events that bracket an extremal:

- :func:`segments` and :func:`crossings`: the wavefront segment between two rays sweeps over
  a point (the goal, the start) between two samples;
- :func:`winding`: the loop ray a - segment - ray b winds around a point (the wavefront
  between far-apart rays is curved, so the segment test can miss it);
- :func:`close_approach_mask`: time-local minima of a ray's distance to a point that no
  neighbouring ray beats at about the same time;
- :func:`refine_levels`, :func:`samples_needed` and :func:`pad_samples`: the level-by-level
  refinement of the ray intervals that hold events (new rays followed only as far as needed).

Ray arrays are (..., G) over the G samples of the time grid, NaN where a ray was not followed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np


class Segments(NamedTuple):
    """The wavefront segments a -> b at every sample, seen from a point."""

    side: np.ndarray  # e x (point - a): the sign says which side of the segment's line the point is on
    along: np.ndarray  # (point - a) . e / |e|^2: the point's projection, 0 at ray a, 1 at ray b
    length2: np.ndarray  # |e|^2, the squared segment length


def segments(ax, ay, bx, by, point) -> Segments:
    """:class:`Segments` of rays a and b (coordinates (..., G)) relative to ``point``."""
    ex, ey = bx - ax, by - ay
    wx, wy = point[0] - ax, point[1] - ay
    ee = ex * ex + ey * ey
    return Segments(ex * wy - ey * wx, (ex * wx + ey * wy) / np.maximum(ee, 1e-300), ee)


def crossings(seg: Segments, wide: float, wide_at_both_samples: bool = True) -> np.ndarray:
    """Mask (..., G - 1): the segment sweeps over the point between samples k and k + 1.

    The point changes sides of the segment's line, both segments have a length, and the
    point projects onto the segment (with a quarter of its length to spare on either side) at
    one of the two samples; where the rays are more than ``wide`` apart (at sample k, and with
    ``wide_at_both_samples`` at sample k + 1 too) the segment is a poor stand-in for the
    curved wavefront, so any crossing of its line counts (refinement sorts out false alarms)."""
    side, along, ee = seg
    with np.errstate(invalid="ignore"):
        long = ee > 1e-18
        flip = (np.sign(side[..., :-1]) * np.sign(side[..., 1:]) <= 0) & long[..., :-1] & long[..., 1:]
        within = (along > -0.25) & (along < 1.25)
        far = ee > wide * wide
        near_k = within[..., :-1] | far[..., :-1]
        near_k1 = within[..., 1:] | far[..., 1:] if wide_at_both_samples else within[..., 1:]
        return flip & (near_k | near_k1)


def winding(ax, ay, bx, by, point) -> tuple[np.ndarray, np.ndarray]:
    """(wind, seg) (..., G): the winding angle around ``point`` of the loop ray a from sample 0
    to k, the segment to ray b, back along ray b to sample 0, less that of the first segment
    (|wind| > pi: the loop encloses the point, so an extremal between the two rays reaches it),
    and seg, the angle the segment subtends at the point.  NaN after a ray's first NaN."""
    with np.errstate(invalid="ignore"):
        pa = np.unwrap(np.arctan2(ay - point[1], ax - point[0]), axis=-1)
        pb = np.unwrap(np.arctan2(by - point[1], bx - point[0]), axis=-1)
        seg = np.angle(np.exp(1j * (pb - pa)))
        wind = (pa - pa[..., :1]) + seg - (pb - pb[..., :1]) - seg[..., :1]
    return wind, seg


def close_approach_mask(d, near: float, circular: bool) -> np.ndarray:
    """Mask (..., M, G) of the close approaches in the distances d (..., M, G) of M neighbouring
    rays to a point: a time-local minimum (no later sample as close, no earlier one closer),
    closer than ``near``, and not beaten by ray i - 1 or i + 1 within +-max(2, G // 20) samples.
    ``circular``: the rays go round a circle (ray 0 and ray M - 1 are neighbours, and fewer than
    three rays have none); otherwise the end rays have one neighbour.  Non-finite d is far."""
    from scipy.ndimage import minimum_filter1d

    d = np.where(np.isfinite(d), d, np.inf)
    m, g = d.shape[-2:]
    win = minimum_filter1d(d, size=2 * max(2, g // 20) + 1, axis=-1, mode="nearest")
    if circular:
        nb = np.minimum(np.roll(win, -1, axis=-2), np.roll(win, 1, axis=-2)) if m > 2 else np.full(d.shape, np.inf)
    else:
        inf = np.full(d.shape[:-2] + (1, g), np.inf)
        nb = np.minimum(np.concatenate([win[..., 1:, :], inf], axis=-2),
                        np.concatenate([inf, win[..., :-1, :]], axis=-2))
    out = np.zeros(d.shape, dtype=bool)
    mid = d[..., 1:-1]
    out[..., 1:-1] = (mid <= d[..., :-2]) & (mid < d[..., 2:]) & (mid < near) & (mid <= nb[..., 1:-1])
    return out


class Split(NamedTuple):
    """A ray interval chosen for refinement."""

    priority: float  # lower first
    interval: object  # whatever the sweep calls an interval (its two rays)
    samples: int  # how many samples of the time grid its new rays need


def samples_needed(k) -> int:
    """Samples new rays need to reach past an event at sample ``k``: 20 % more, plus 8."""
    return int(1.2 * k) + 8


def pad_samples(values: np.ndarray, n: int, fill=np.nan) -> np.ndarray:
    """``values`` (..., k) padded with ``fill`` to (..., n) samples (a ray not followed further)."""
    out = np.full(values.shape[:-1] + (n,), fill, dtype=values.dtype)
    out[..., :values.shape[-1]] = values
    return out


def refine_levels(intervals: list, scan: Callable[[list, int], list[Split]],
                  split: Callable[[list[Split], int], list | None], depth: int, n_grid: int) -> None:
    """Refine ray intervals level by level: ``scan(intervals, level)`` records what the intervals
    resolve and returns the :class:`Split` s to refine (none: done); after the last level
    (``depth``) nothing more is refined.  ``split(chosen, n)`` integrates the new rays of the
    chosen intervals on the first ``n`` samples (the most any of them needs, at most ``n_grid``)
    and returns the new intervals (None when the integration failed: done)."""
    for level in range(depth + 1):
        chosen = scan(intervals, level)
        if not chosen or level == depth:
            return
        intervals = split(chosen, min(n_grid, max(c.samples for c in chosen)))
        if intervals is None:
            return
