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


"""Duty cycles (Eq 30), recorded trajectories and the swept-coverage integral."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from ballscrew_thermal.core.duty import (
    overlap_m, swept_overlap_m, swept_overlap_sum_m, Trajectory, triangle_position_m)
from ballscrew_thermal.core.errors import ParameterError
from ballscrew_thermal.core.params import Condition, load_conditions, Segment


def test_eq30_by_hand():
    v = 0.09  # 5.4 m/min
    # 0.2 m stroke from 0.6: 2.222 s up, then down
    assert triangle_position_m(0.0, 0.6, 0.8, v) == pytest.approx(0.6)
    assert triangle_position_m(1.0, 0.6, 0.8, v) == pytest.approx(0.69)
    assert triangle_position_m(3.0, 0.6, 0.8, v) == pytest.approx(0.8 - (0.27 - 0.2))
    assert triangle_position_m(200.0 / 90.0 * 2, 0.6, 0.8, v) == pytest.approx(0.6)


@pytest.mark.parametrize('name', ['1', '2', '3', '4'])
def test_condition_knots_follow_eq30(name):
    cond = load_conditions()[name]
    seg = cond.segments[0]
    traj = Trajectory.from_condition(cond)
    t = np.linspace(0.0, cond.duration_s, 20001)
    expected = triangle_position_m(t, seg.p1_m, seg.p2_m, seg.feed_m_per_min / 60.0)
    assert np.abs(traj.position_m(t) - expected).max() < 1e-9
    assert traj.end_s == cond.duration_s
    v = np.abs(traj.speed_m_per_s(t[:-1] + 1e-3))
    assert np.allclose(v, 0.09)


def test_multi_segment_condition_5_moves_on_to_each_range():
    cond = load_conditions()['5']
    traj = Trajectory.from_condition(cond)
    for k, seg in enumerate(cond.segments):
        # a little after the start (the traverse to p1 takes at most 0.8 / 0.09 s)
        t = np.linspace(1800.0 * k + 10.0, 1800.0 * (k + 1), 5000)
        x = traj.position_m(t)
        assert x.min() >= seg.p1_m - 1e-9 and x.max() <= seg.p2_m + 1e-9
        assert x.max() - x.min() > 0.9 * (seg.p2_m - seg.p1_m)
    assert traj.end_s == 5400.0


def test_idle_segment_rests_where_the_nut_was():
    segments = (Segment(100.0, 5.4, 0.0, 0.3), Segment(50.0), Segment(10.0, 5.4, 0.0, 0.3))
    cond = Condition('idle', segments)
    traj = Trajectory.from_condition(cond)
    x_end = traj.position_m(100.0)
    assert np.allclose(traj.position_m(np.linspace(100.0, 150.0, 11)), x_end)
    assert np.all(traj.speed_m_per_s(np.linspace(100.5, 149.5, 11)) == 0.0)
    assert traj.end_s == 160.0


def test_recorded_samples_compress_to_the_reversals():
    cond = load_conditions()['4']
    t = np.arange(0.0, 600.0, 0.1)  # 10 Hz, as a JointState recording
    x = Trajectory.from_condition(cond).position_m(t)
    traj = Trajectory.from_samples(t, x, tolerance_m=1e-6)
    reversals = int(600.0 / (0.2 / 0.09))
    # the samples either side of each reversal are left, the straight runs merged
    assert traj.t_s.size <= 2 * reversals + 2
    assert np.abs(traj.position_m(t) - x).max() <= 2e-6


def test_noisy_samples_merge_within_the_tolerance():
    cond = load_conditions()['4']
    t = np.arange(0.0, 120.0, 0.1)
    rng = np.random.default_rng(3)
    x = Trajectory.from_condition(cond).position_m(t) + rng.normal(0.0, 2e-7, t.size)
    traj = Trajectory.from_samples(t, x, tolerance_m=1e-6)
    # no sample lies on its neighbours' chord: the greedy merge does the work
    assert traj.t_s.size < t.size / 4
    assert np.abs(traj.position_m(t) - x).max() <= 2e-6


def test_recorded_samples_are_cleaned():
    t = np.array([0.0, 2.0, 1.0, 1.0, np.nan, 3.0])
    x = np.array([0.0, 0.2, 0.1, 0.15, 0.5, np.inf])
    traj = Trajectory.from_samples(t, x)
    assert traj.t_s.tolist() == [0.0, 1.0, 2.0]
    with pytest.raises(ParameterError, match='no finite'):
        Trajectory.from_samples([np.nan], [0.0])
    with pytest.raises(ParameterError, match='strictly increasing'):
        Trajectory(np.array([0.0, 0.0]), np.array([0.0, 1.0]))


def test_trajectory_checks_are_np_diff_s():
    """Knots refused exactly when np.diff(t) > 0 fails or a value is not finite."""
    nan, inf, tiny = float('nan'), float('inf'), 5e-324
    for t in ([0.0], [0.0, 1.0], [0.0, 0.0], [1.0, 0.0], [0.0, tiny], [tiny, 0.0],
              [-1e308, 1e308], [0.0, 1.0, 1.0, 2.0], [0.0, nan], [0.0, inf],
              [1.7e9, 1.7e9 + 1e-6]):
        t = np.array(t)
        for x in (np.zeros(t.size), np.full(t.size, nan)):
            with np.errstate(over='ignore'):
                ok = np.all(np.isfinite(t)) and np.all(np.isfinite(x)) and (
                    t.size < 2 or np.all(np.diff(t) > 0.0))
            if ok:
                Trajectory(t, x)
            else:
                with pytest.raises(ParameterError):
                    Trajectory(t, x)


def test_overlap_is_the_clipped_nut():
    """overlap_m is clip(u + L, a, b) - clip(u, a, b), bit for bit, as it broadcasts."""
    rng = np.random.default_rng(5)
    faces = np.linspace(0.0, 1.2, 301)
    a, b = faces[:-1], faces[1:]
    for u in (0.3, -0.5, 2.0, 0.0, 1.2 - 0.12, rng.uniform(-0.2, 1.4, 40),
              rng.uniform(-0.2, 1.4, (3, 7))):
        for lo, hi in ((0, 300), (70, 110), (299, 300)):
            want = np.clip(np.asarray(u)[..., None] + 0.12, a[lo:hi], b[lo:hi]) - np.clip(
                np.asarray(u)[..., None], a[lo:hi], b[lo:hi])
            np.testing.assert_array_equal(overlap_m(u, 0.12, a[lo:hi], b[lo:hi]), want)


def test_swept_overlap_against_quadrature():
    faces = np.linspace(0.0, 1.8, 1801)
    a, b = faces[:-1], faces[1:]
    rng = np.random.default_rng(3)
    u0 = rng.uniform(0.3, 1.2, 6)
    u1 = u0 + rng.uniform(-0.3, 0.3, 6)
    exact = swept_overlap_m(u0, u1, 0.12, a, b)
    # independent: the midpoint rule over 20000 nut positions
    s = (np.arange(20000) + 0.5) / 20000
    for k in range(u0.size):
        quad = overlap_m(u0[k] + s * (u1[k] - u0[k]), 0.12, a, b).mean(axis=0)
        assert np.abs(exact[k] - quad).max() < 2e-9
        assert exact[k].sum() == pytest.approx(0.12, abs=1e-12)  # the nut's whole length


def test_swept_overlap_of_a_resting_nut():
    faces = np.linspace(0.0, 1.0, 11)
    got = swept_overlap_m(np.array([0.25]), np.array([0.25]), 0.12, faces[:-1], faces[1:])[0]
    assert got[2] == pytest.approx(0.05) and got[3] == pytest.approx(0.07)
    assert got.sum() == pytest.approx(0.12)


def _exact_mean_overlap(u0: Fraction, u1: Fraction, a: Fraction, b: Fraction,
                        length: Fraction) -> Fraction:
    """Return the nut's mean overlap with [a, b] over u0 -> u1, in rational arithmetic."""
    def q(z: Fraction) -> Fraction:
        return max(z - a, Fraction(0)) ** 2 - max(z - b, Fraction(0)) ** 2

    def antiderivative(u: Fraction) -> Fraction:
        return (q(u + length) - q(u)) / 2

    if u1 != u0:
        return (antiderivative(u1) - antiderivative(u0)) / (u1 - u0)
    return min(max(u0 + length, a), b) - min(max(u0, a), b)


def _random_pieces(rng: np.random.Generator, size: int, on_faces: bool
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Pieces anywhere near a 1.8 m screw: resting, micrometres, longer than the nut."""
    u0 = rng.uniform(-0.2, 1.9, size)
    if on_faces:
        u0 = np.round(u0, 3)
    u1 = u0 + rng.choice([0.0, 1e-6, 1e-3, 0.05, 0.3, 1.0], size) * rng.uniform(-1, 1, size)
    return u0, u1


@pytest.mark.parametrize('uniform', [True, False])
def test_swept_overlap_sum_is_exact_over_random_pieces(uniform):
    """
    The weighted sum over pieces, cell by cell, against the pieces one at a time.

    Every cell is compared with ``weights @ swept_overlap_m`` over all cells
    (the cells each piece covers, passes and misses found independently);
    sampled cells with rational arithmetic; the whole screw takes exactly the
    part of the nut that is on it.
    """
    rng = np.random.default_rng(11)
    faces = np.linspace(0.0, 1.8, 1801)
    if not uniform:
        faces = np.concatenate(([0.0], np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 1800))))
    length = 0.12
    for draw in range(40):
        size = int(rng.integers(1, 40))
        u0, u1 = _random_pieces(rng, size, on_faces=draw % 3 == 0)
        weights = rng.uniform(0.0, 1.0, (2, size))
        got = swept_overlap_sum_m(u0, u1, weights, length, faces)
        assert got.shape == (2, 1800)
        dense = weights @ swept_overlap_m(u0, u1, length, faces[:-1], faces[1:])
        np.testing.assert_allclose(got, dense, rtol=0.0, atol=1e-12)
        for i in rng.integers(0, 1800, 8).tolist() + np.flatnonzero(got[0])[:8].tolist():
            a, b = Fraction(faces[i]), Fraction(faces[i + 1])
            for row in range(2):
                want = sum(Fraction(weights[row, p]) * _exact_mean_overlap(
                    Fraction(u0[p]), Fraction(u1[p]), a, b, Fraction(length))
                    for p in range(size))
                assert abs(float(Fraction(got[row, i]) - want)) < 1e-15, (draw, i)
        # the whole screw as one cell: what of the nut is on it, on average
        on_screw = [float(_exact_mean_overlap(Fraction(u0[p]), Fraction(u1[p]), Fraction(0),
                                              Fraction(faces[-1]), Fraction(length)))
                    for p in range(size)]
        np.testing.assert_allclose(got.sum(axis=1), weights @ on_screw, rtol=1e-12,
                                   atol=1e-15)


def test_swept_overlap_sum_of_no_pieces_and_of_one_weight_row():
    faces = np.linspace(0.0, 1.0, 101)
    empty = np.array([])
    assert np.array_equal(swept_overlap_sum_m(empty, empty, np.zeros((2, 0)), 0.12, faces),
                          np.zeros((2, 100)))
    one = swept_overlap_sum_m(np.array([0.255]), np.array([0.255]), [1.0], 0.12, faces)
    # a resting nut over [0.255, 0.375]: half of cell 25, cells 26..36 whole, half of 37
    assert one.shape == (1, 100)
    want = np.zeros(100)
    want[25], want[26:37], want[37] = 0.005, 0.01, 0.005
    np.testing.assert_allclose(one[0], want, rtol=0.0, atol=1e-15)


def test_pieces_shorter_than_a_nanometre_across_a_face_are_exact():
    """Either end of the nut a picometre to a nanometre across a face: exact to rounding."""
    faces = np.linspace(0.0, 1.8, 1801)
    length = 0.12
    for face in (100, 777, 1500):
        for end in (0.0, -length):  # the rear end on the face, then the front end
            for du in (1e-12, -1e-12, 1e-10, -3e-10, 9e-10):
                u0 = np.array([faces[face] + end - 0.5 * du])
                u1 = u0 + du
                got = swept_overlap_sum_m(u0, u1, [1.0], length, faces)[0]
                single = swept_overlap_m(u0, u1, length, faces[:-1], faces[1:])[0]
                for i in range(face - 2, face + 2):
                    want = _exact_mean_overlap(Fraction(u0[0]), Fraction(u1[0]),
                                               Fraction(faces[i]), Fraction(faces[i + 1]),
                                               Fraction(length))
                    assert abs(float(Fraction(got[i]) - want)) < 1e-15, (face, end, du, i)
                    assert abs(float(Fraction(single[i]) - want)) < 1e-15, (face, end, du, i)
