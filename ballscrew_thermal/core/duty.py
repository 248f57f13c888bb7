# Copyright 2026 The ballscrew_thermal authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.


"""
Axis motion: the paper's duty cycles (Eq 30) and recorded trajectories.

A :class:`Trajectory` is the nut's axis coordinate ``x(t)`` as a piecewise
linear function through knots; the triangle wave of Eq 30 is exactly such a
function with knots at the reversals, and a recorded ``(t, x)`` series is one
with knots at the samples (collinear samples are merged). Before the first
knot and after the last the nut rests.

:func:`swept_overlap_m` gives the exact time integral of the nut's overlap
with each cell while it moves linearly, which is what lets the implicit
solver apply the nut's heat as the exact average of its swept coverage over a
step much longer than the time the nut takes to cross a cell.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Literal, NamedTuple

import numpy as np
import numpy.typing as npt

from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.params import Condition, Segment

#: Off the chord of its neighbours by less than this [m], a sample lies on a straight run.
STRAIGHT_M = 1e-12


FloatArray = npt.NDArray[np.float64]


def triangle_position_m(t_s: npt.ArrayLike, p1_m: float, p2_m: float,
                        speed_m_per_s: float) -> FloatArray:
    """Nut position of paper Eq 30: back and forth between p1 and p2, from p1 at t = 0."""
    t = np.asarray(t_s, dtype=float)
    lop = p2_m - p1_m
    k = np.floor(speed_m_per_s * t / lop)
    odd = np.mod(k, 2.0) == 1.0
    up = speed_m_per_s * t - k * lop + p1_m
    down = (k + 1.0) * lop - speed_m_per_s * t + p1_m
    return np.where(odd, down, up)


class Pieces(NamedTuple):
    """Linear pieces of motion within one time step."""

    duration_s: FloatArray  #: duration of each piece [s]
    x0_m: FloatArray        #: axis coordinate at its start [m]
    x1_m: FloatArray        #: axis coordinate at its end [m]
    interval: npt.NDArray[np.int_]  #: trajectory interval (-1: before the first knot)
    full: npt.NDArray[np.bool_]     #: True where the piece is a whole interval


@dataclass(frozen=True)
class Trajectory:
    """Piecewise linear nut motion through knots (``t_s`` strictly increasing)."""

    t_s: FloatArray
    x_m: FloatArray

    def __post_init__(self) -> None:
        """Normalise to float arrays and check the knots."""
        t = np.asarray(self.t_s, dtype=float)
        x = np.asarray(self.x_m, dtype=float)
        if t.ndim != 1 or t.shape != x.shape or t.size < 1:
            raise ParameterError('trajectory: t_s and x_m must be 1-D arrays of equal length')
        # array methods, not np.all and np.diff: a live step's few knots cost no wrappers
        if not (np.isfinite(t).all() and np.isfinite(x).all()):
            raise ParameterError('trajectory: t_s and x_m must be finite')
        if t.size > 1 and not (t[1:] > t[:-1]).all():  # finite: as np.diff(t) > 0
            raise ParameterError('trajectory: t_s must be strictly increasing')
        object.__setattr__(self, 't_s', t)
        object.__setattr__(self, 'x_m', x)

    @property
    def start_s(self) -> float:
        """Time of the first knot [s]."""
        return float(self.t_s[0])

    @property
    def end_s(self) -> float:
        """Time of the last knot [s]."""
        return float(self.t_s[-1])

    def position_m(self, t_s: npt.ArrayLike) -> FloatArray:
        """Axis coordinate x [m] at the given times (resting outside the knots)."""
        return np.interp(t_s, self.t_s, self.x_m)

    def speed_m_per_s(self, t_s: npt.ArrayLike) -> FloatArray:
        """Signed speed [m/s] at the given times (that of the piece they fall in)."""
        t = np.asarray(t_s, dtype=float)
        if self.t_s.size < 2:
            return np.zeros_like(t)
        v = np.diff(self.x_m) / np.diff(self.t_s)
        i = np.searchsorted(self.t_s, t, side='right') - 1
        inside = (i >= 0) & (i < v.size)
        return np.where(inside, v[np.clip(i, 0, v.size - 1)], 0.0)

    def pieces(self, ta_s: float, tb_s: float) -> Pieces:
        """Split [ta, tb] at the knots into linear pieces of motion."""
        t = self.t_s
        i0 = int(np.searchsorted(t, ta_s, side='right'))
        i1 = int(np.searchsorted(t, tb_s, side='left'))
        times = np.empty(i1 - i0 + 2)
        times[0] = ta_s
        times[1:-1] = t[i0:i1]
        times[-1] = tb_s
        xs = np.interp(times, t, self.x_m)
        dur = np.diff(times)
        interval = np.arange(i0 - 1, i1)
        full = np.ones(dur.size, dtype=bool)
        full[0] = full[-1] = False
        keep = dur > 0.0
        return Pieces(dur[keep], xs[:-1][keep], xs[1:][keep], interval[keep], full[keep])

    def interval_speeds_m_per_s(self) -> FloatArray:
        """Speed of every interval, with rest (0) before the first and after the last knot."""
        v = np.zeros(self.t_s.size + 1)
        if self.t_s.size > 1:
            v[1:-1] = np.diff(self.x_m) / np.diff(self.t_s)
        return v

    def shifted(self, offset_s: float) -> 'Trajectory':
        """Return the same motion with every knot time shifted by ``offset_s``."""
        return Trajectory(self.t_s + offset_s, self.x_m)

    @classmethod
    def from_condition(cls, condition: Condition, *, start_x_m: float | None = None,
                       start_s: float = 0.0) -> 'Trajectory':
        """
        Knots of a working condition (Eq 30 per segment; idle segments rest).

        At the start of a moving segment the nut first travels at the
        segment's feed from where it is to ``p1`` (within the segment's time),
        then follows Eq 30.
        """
        segs = condition.segments
        x = start_x_m if start_x_m is not None else _first_position(segs)
        times, xs = [np.array([start_s])], [np.array([x])]
        t = start_s
        for seg in segs:
            kt, kx = _segment_knots(seg, t, x)
            times.append(kt)
            xs.append(kx)
            t += seg.duration_s
            x = float(kx[-1]) if kx.size else x
        tt = np.concatenate(times)
        xx = np.concatenate(xs)
        keep = np.concatenate(([True], np.diff(tt) > 1e-12))
        return cls(tt[keep], xx[keep])

    @classmethod
    def from_samples(cls, t_s: npt.ArrayLike, x_m: npt.ArrayLike,
                     tolerance_m: float = 1e-6) -> 'Trajectory':
        """
        Trajectory through recorded samples, merging collinear ones.

        Non-finite samples are dropped, samples are sorted by time and
        duplicates of a time are averaged away (the last one is kept). A knot
        is removed where dropping it moves the path by less than
        ``tolerance_m``; the result is checked against every sample.
        """
        t = np.asarray(t_s, dtype=float)
        x = np.asarray(x_m, dtype=float)
        ok = np.isfinite(t) & np.isfinite(x)
        t, x = t[ok], x[ok]
        if t.size == 0:
            raise ParameterError('trajectory: no finite (time, position) samples')
        order = np.argsort(t, kind='stable')
        t, x = t[order], x[order]
        last = np.concatenate((np.diff(t) > 0.0, [True]))
        t, x = t[last], x[last]
        if t.size <= 2:
            return cls(t, x)
        # samples on the chord of their neighbours (a straight run at one speed) go
        # first, at once; the greedy merge then sees the corners only
        inner = np.abs(x[1:-1] - x[:-2] - (x[2:] - x[:-2]) * (t[1:-1] - t[:-2])
                       / (t[2:] - t[:-2])) > STRAIGHT_M
        idx = np.flatnonzero(np.concatenate(([True], inner, [True])))

        def through(kept: npt.NDArray[np.int_]) -> 'Trajectory | None':
            out = cls(t[kept], x[kept])
            return out if np.max(np.abs(out.position_m(t) - x)) <= 2.0 * tolerance_m else None

        out = through(idx[_collinear_keep(t[idx], x[idx], tolerance_m)])
        if out is None:  # the greedy merge on every sample, if that moved the path
            out = through(np.flatnonzero(_collinear_keep(t, x, tolerance_m)))
        return cls(t, x) if out is None else out


def _first_position(segments: tuple[Segment, ...]) -> float:
    for seg in segments:
        if not seg.idle:
            return seg.p1_m
    return segments[0].p1_m


def _segment_knots(seg: Segment, t0: float, x0: float) -> tuple[FloatArray, FloatArray]:
    """Knots after t0 of one segment that starts with the nut at x0."""
    t_end = t0 + seg.duration_s
    if seg.idle:
        return np.array([t_end]), np.array([x0])
    v = seg.feed_m_per_min / 60.0
    times, xs = [], []
    t = t0
    if abs(x0 - seg.p1_m) > 1e-12:
        t_go = abs(seg.p1_m - x0) / v
        if t + t_go >= t_end:
            frac = (t_end - t) / t_go
            return np.array([t_end]), np.array([x0 + frac * (seg.p1_m - x0)])
        t += t_go
        times.append(t)
        xs.append(seg.p1_m)
    stroke_s = (seg.p2_m - seg.p1_m) / v
    n_full = int(math.floor((t_end - t) / stroke_s + 1e-9))
    k = np.arange(1, n_full + 1)
    times.extend((t + k * stroke_s).tolist())
    xs.extend(np.where(k % 2 == 1, seg.p2_m, seg.p1_m).tolist())
    if not times or times[-1] < t_end - 1e-9:
        times.append(t_end)
        xs.append(float(triangle_position_m(t_end - t, seg.p1_m, seg.p2_m, v)))
    times[-1] = t_end
    return np.array(times), np.array(xs)


def _collinear_keep(t: FloatArray, x: FloatArray, tol: float) -> npt.NDArray[np.bool_]:
    """Mark knots to keep: those whose removal would move the path by > tol."""
    keep = np.ones(t.size, dtype=bool)
    anchor = 0
    for i in range(1, t.size - 1):
        # deviation of sample i from the chord anchor -> i+1
        ta, xa, tb, xb = t[anchor], x[anchor], t[i + 1], x[i + 1]
        seg = slice(anchor + 1, i + 1)
        chord = xa + (xb - xa) * (t[seg] - ta) / (tb - ta)
        if np.max(np.abs(chord - x[seg])) > tol:
            anchor = i
        else:
            keep[i] = False
        if i - anchor > 64:  # bound the work per knot
            anchor = i
            keep[i] = True
    return keep


def overlap_m(u_m: npt.ArrayLike, nut_length_m: float, a_m: FloatArray,
              b_m: FloatArray) -> FloatArray:
    """Overlap length of the nut [u, u + L_n] with cells [a, b] (broadcasts)."""
    u = np.asarray(u_m, dtype=float)[..., None]
    # clip(z, a, b), without np.clip's checks (a third of the cost for a few cells)
    return (np.minimum(np.maximum(u + nut_length_m, a_m), b_m)
            - np.minimum(np.maximum(u, a_m), b_m))


def _mean_clip_m(p: FloatArray, r: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """
    Mean of ``clip(v, a, b) - a`` over ``v`` from p to r (p <= r; its value at p == r).

    The parts of [p, r] above b and inside [a, b] enter by their shares of
    its length, ratios of differences of nearby numbers: exact to rounding
    however short the interval.
    """
    d = r - p
    lo, hi = np.maximum(p, a), np.minimum(r, b)
    moving = d > 0.0
    mean = ((b - a) * np.maximum(r - np.maximum(p, b), 0.0)
            + np.maximum(hi - lo, 0.0) * (0.5 * (lo + hi) - a)) / np.where(moving, d, 1.0)
    if moving.all():
        return mean
    return np.where(moving, mean, np.minimum(lo, b) - a)


def _swept_mean_m(u0: FloatArray, u1: FloatArray, nut_length_m: float, a: FloatArray,
                  b: FloatArray) -> FloatArray:
    """:func:`swept_overlap_m` on broadcast arrays: the front end's mean clip less the rear's."""
    lo, hi = np.minimum(u0, u1), np.maximum(u0, u1)
    return (_mean_clip_m(lo + nut_length_m, hi + nut_length_m, a, b)
            - _mean_clip_m(lo, hi, a, b))


def swept_overlap_m(u0_m: FloatArray, u1_m: FloatArray, nut_length_m: float,
                    a_m: FloatArray, b_m: FloatArray) -> FloatArray:
    """
    Mean overlap [m] of each cell [a, b] with the nut while it moves u0 -> u1.

    The overlap is ``g(u) = clip(u + L, a, b) - clip(u, a, b)``. Over a
    linear motion, each clip's mean is that of a piecewise linear function,
    exact: the share of the swept interval below ``a`` gives ``a``, the share
    above ``b`` gives ``b``, the share inside gives its midpoint. Returns
    shape ``(pieces, cells)``.
    """
    u0 = np.asarray(u0_m, dtype=float)[:, None]
    u1 = np.asarray(u1_m, dtype=float)[:, None]
    return _swept_mean_m(u0, u1, nut_length_m, a_m, b_m)


def swept_overlap_sum_m(u0_m: FloatArray, u1_m: FloatArray, weights: npt.ArrayLike,
                        nut_length_m: float, faces_m: FloatArray) -> FloatArray:
    """
    ``weights @ swept_overlap_m(u0, u1, L, faces[:-1], faces[1:])``, in work per piece.

    A cell the nut covers during the whole piece has the cell's width as its
    mean overlap, one outside its reach none; only the cells the nut's two
    ends pass over take the formula of :func:`swept_overlap_m`. So the
    work is a few cells per piece, not the pieces' whole span of cells each.
    ``weights`` has shape ``(rows, pieces)``; returns ``(rows, cells)``.
    """
    u0 = np.asarray(u0_m, dtype=float)
    u1 = np.asarray(u1_m, dtype=float)
    w = np.atleast_2d(np.asarray(weights, dtype=float))
    faces = np.asarray(faces_m, dtype=float)
    n = faces.size - 1
    lo_u, hi_u = np.minimum(u0, u1), np.maximum(u0, u1)
    ln = nut_length_m

    def cell(x: FloatArray, side: Literal['left', 'right'], shift: int
             ) -> npt.NDArray[np.int_]:
        return np.minimum(np.maximum(np.searchsorted(faces, x, side=side) + shift, 0), n)

    # covered throughout: the cells with a >= max(u0, u1) and b <= min(u0, u1) + L
    full0, full1 = cell(hi_u, 'left', 0), cell(lo_u + ln, 'right', -1)
    # the cells the nut's rear end passes, then those its front end passes (not again)
    lo1, hi1 = cell(lo_u, 'right', -1), full0
    lo2, hi2 = np.maximum(full1, hi1), cell(hi_u + ln, 'left', 0)
    lo = np.concatenate((lo1, lo2))
    count = np.maximum(np.concatenate((hi1, hi2)) - lo, 0)
    piece = np.repeat(np.tile(np.arange(u0.size), 2), count)
    ends = np.cumsum(count)
    cells = np.repeat(lo - (ends - count), count) + np.arange(int(ends[-1]) if ends.size else 0)
    mean = _swept_mean_m(u0[piece], u1[piece], ln, faces[cells], faces[cells + 1])
    width = np.diff(faces)
    covered = full1 > full0
    out = np.empty((w.shape[0], n))
    for row, wr in zip(out, w):
        edges = (np.bincount(full0[covered], wr[covered], n + 1)
                 - np.bincount(full1[covered], wr[covered], n + 1))
        row[:] = np.cumsum(edges[:n]) * width + np.bincount(cells, wr[piece] * mean, n)
    return out
