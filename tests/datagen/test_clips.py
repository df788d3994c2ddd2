"""Unit tests of datagen.clips: clip windows, per-clip track selection, clip track slices, stable seeds.

The expectations are worked out by hand from each function's docstring. No test uses the function under
test to produce its own expected value. ``select_tracks`` in particular is the oracle that the converter
tests compare against, so it gets hand-built cases here.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

from datagen import clips
from datagen.format.sample import Tracks

# ---------------------------------------------------------------------------------------------------------
# select_tracks
# ---------------------------------------------------------------------------------------------------------


def _ten_tracks():
    """L = 4 frames, N = 10 tracks, with the displacement range (over valid frames) of each track set by hand.

    track  motion over valid frames                          visible        valid        eligible
    0      x 1, 2, 1.5, (NaN at invalid frame 3) -> 1.0      all            frames 0-2   yes
    1      x 0, 5, 0, 0 (out and back)           -> 5.0      all            all          yes
    2      static at (7, 7, 7)                   -> 0.0      all            all          yes
    3      y 0, 1, 2, 3                          -> 3.0      frame 0 only   all          yes (visible once)
    4      x 0, 100, -100, 50                    -> (200)    frame 1        frame 1 only no  (valid once)
    5      x 0, 20, 0, 20                        -> 20       never          all          no  (never visible)
    6      (0.6, 0.8, 0) * [0, 2, 4, 4]          -> 4.0      all            all          yes
    7      z 0, 2, (1000 at invalid frame 2), 1  -> 2.0      all            not frame 2  yes
    8      static at (0.5, 0.5, 0.5)             -> 0.0      frame 3 only   all          yes
    9      x 0, 0.1, 0.2, 0.25                   -> 0.25     all            all          yes

    Eligible: [0, 1, 2, 3, 6, 7, 8, 9]; ranked by motion: 1 (5), 6 (4), 3 (3), 7 (2), 0 (1), 9 (0.25), {2, 8} (0).
    """
    L, N = 4, 10
    xyz = np.zeros((L, N, 3))
    visible = np.ones((L, N), bool)
    valid = np.ones((L, N), bool)

    xyz[:, 0, 0] = [1.0, 2.0, 1.5, np.nan]
    valid[3, 0] = False
    xyz[:, 1, 0] = [0.0, 5.0, 0.0, 0.0]
    xyz[:, 2] = 7.0
    xyz[:, 3, 1] = [0.0, 1.0, 2.0, 3.0]
    visible[:, 3] = [True, False, False, False]
    xyz[:, 4, 0] = [0.0, 100.0, -100.0, 50.0]
    valid[:, 4] = [False, True, False, False]
    visible[:, 4] = [False, True, False, False]
    xyz[:, 5, 0] = [0.0, 20.0, 0.0, 20.0]
    visible[:, 5] = False
    xyz[:, 6] = np.outer([0.0, 2.0, 4.0, 4.0], [0.6, 0.8, 0.0])
    xyz[:, 7, 2] = [0.0, 2.0, 1000.0, 1.0]
    valid[2, 7] = False
    xyz[:, 8] = 0.5
    visible[:, 8] = [False, False, False, True]
    xyz[:, 9, 0] = [0.0, 0.1, 0.2, 0.25]
    return xyz, visible, valid


ELIGIBLE = [0, 1, 2, 3, 6, 7, 8, 9]
SEEDS = range(40)


def _check_index_array(rows):
    assert isinstance(rows, np.ndarray) and rows.dtype == np.int64 and rows.ndim == 1
    assert np.all(np.diff(rows) > 0), f"not sorted / not unique: {rows}"


@pytest.mark.parametrize("cap", [None, 8, 9, 10, 1000])
def test_select_keeps_every_eligible_track_when_cap_is_none_or_not_exceeded(cap):
    """Candidates are tracks visible at least once and valid at least twice. Capping starts only
    'if more than cap remain', so with cap >= #eligible (8 here, even though N = 10) or cap None, every
    eligible track is kept and nothing else is."""
    xyz, vis, val = _ten_tracks()
    for seed in (0, 1, 12345):
        rows = clips.select_tracks(xyz, vis, val, cap, seed)
        _check_index_array(rows)
        assert rows.tolist() == ELIGIBLE


def test_select_cap4_half_moving_keeps_the_two_most_moving_plus_two_seeded_others():
    """cap 4, moving_fraction 0.5: 2 places go to the two most-moving eligible tracks (1: 5.0, 6: 4.0).
    The other 2 are drawn from the remaining eligible tracks {0, 2, 3, 7, 8, 9}. Tracks 4 (valid once,
    range 200) and 5 (never visible, range 20) move most but are never eligible. Track 7 jumps to 1000
    at a frame where it is invalid, and that jump must not count, so 7 is not forced ahead of 6."""
    xyz, vis, val = _ten_tracks()
    for seed in SEEDS:
        rows = clips.select_tracks(xyz, vis, val, 4, seed, moving_fraction=0.5)
        _check_index_array(rows)
        assert len(rows) == 4, (seed, rows)
        assert {1, 6} <= set(rows.tolist()), (seed, rows)
        others = set(rows.tolist()) - {1, 6}
        assert len(others) == 2 and others <= {0, 2, 3, 7, 8, 9}, (seed, rows)


@pytest.mark.parametrize(
    "fraction, forced, pool",
    [
        (0.25, {1}, {0, 2, 3, 6, 7, 8, 9}),
        (0.75, {1, 6, 3}, {0, 2, 7, 8, 9}),
    ],
)
def test_select_moving_fraction_sets_how_many_are_forced(fraction, forced, pool):
    """round(cap * moving_fraction) of the cap goes to the top movers, and the rest is drawn from the others."""
    xyz, vis, val = _ten_tracks()
    for seed in SEEDS:
        rows = set(clips.select_tracks(xyz, vis, val, 4, seed, moving_fraction=fraction).tolist())
        assert len(rows) == 4 and forced <= rows and (rows - forced) <= pool, (seed, sorted(rows))


def test_select_all_moving_is_exactly_the_top_movers_for_any_seed():
    """moving_fraction 1: the whole cap goes to the tracks that move most, so the seed plays no part.
    The top 3 are 1 (5.0), 6 (4.0) and 3 (3.0, visible once). If the invalid frame of track 7 (z = 1000)
    were counted, 7 would rank first and push 3 out. The top 4 add 7 (2.0)."""
    xyz, vis, val = _ten_tracks()
    for seed in SEEDS:
        assert clips.select_tracks(xyz, vis, val, 3, seed, moving_fraction=1.0).tolist() == [1, 3, 6]
        assert clips.select_tracks(xyz, vis, val, 4, seed, moving_fraction=1.0).tolist() == [1, 3, 6, 7]
        assert clips.select_tracks(xyz, vis, val, 5, seed, moving_fraction=1.0).tolist() == [0, 1, 3, 6, 7]


def test_select_motion_is_the_displacement_range_not_net_or_path_length():
    """'displacement range within the clip': A goes 0 -> 1 -> 0 -> 1 (range 1, path length 3), B goes
    0 -> 0 -> 0 -> 2 (range 2, path length 2), C goes 0 -> 3 -> 0 -> 0 (range 3, net displacement 0),
    and D is static. With cap 2 and one forced place, C is forced. Under net displacement (last - first)
    B would be forced, and under path length C would still be forced (path 6), so a second case checks
    A against B: without C, the forced one must be B (range 2 beats A's range 1, although A's path is longer)."""
    xyz = np.zeros((4, 4, 3))
    xyz[:, 0, 0] = [0, 1, 0, 1]  # A
    xyz[:, 1, 0] = [0, 0, 0, 2]  # B
    xyz[:, 2, 0] = [0, 3, 0, 0]  # C
    vis = np.ones((4, 4), bool)
    val = np.ones((4, 4), bool)
    for seed in SEEDS:
        assert clips.select_tracks(xyz, vis, val, 1, seed, moving_fraction=1.0).tolist() == [2]
        rows = clips.select_tracks(xyz[:, [0, 1, 3]], vis[:, :3], val[:, :3], 1, seed, moving_fraction=1.0)
        assert rows.tolist() == [1]  # B (index 1 of [A, B, D])


def test_select_is_deterministic_for_a_seed_and_varies_across_seeds():
    xyz, vis, val = _ten_tracks()
    first = {s: clips.select_tracks(xyz, vis, val, 4, s).tolist() for s in SEEDS}
    again = {s: clips.select_tracks(xyz.copy(), vis.copy(), val.copy(), 4, s).tolist() for s in SEEDS}
    assert first == again
    # the non-forced part differs for some other seed (and the forced part never does)
    others = {s: tuple(sorted(set(r) - {1, 6})) for s, r in first.items()}
    assert any(others[s] != others[0] for s in SEEDS if s != 0)
    assert len(set(others.values())) >= 5  # C(6, 2) = 15 possible pairs; 40 seeds see many of them


def test_select_draws_the_others_uniformly():
    """'the rest is drawn uniformly from the others': across 3000 seeds each of the 6 non-forced eligible
    tracks fills one of the 2 free places with probability 1/3 (expected 1000, sd ~26)."""
    xyz, vis, val = _ten_tracks()
    counts = dict.fromkeys([0, 2, 3, 7, 8, 9], 0)
    for seed in range(3000):
        for r in set(clips.select_tracks(xyz, vis, val, 4, seed).tolist()) - {1, 6}:
            counts[r] += 1
    assert sum(counts.values()) == 6000
    for r, c in counts.items():
        assert abs(c - 1000) < 150, counts


def test_select_ties_in_motion_do_not_depend_on_the_seed():
    """All-moving selection with every track tied at the same motion: the choice among the tied tracks is
    the forced part, not the seeded part, so it is the same for every seed. Only the inline comment
    'ties by index: deterministic' documents this, and it gives the lowest indices."""
    xyz = np.zeros((3, 6, 3))
    xyz[1, :, 0] = 1.0  # every track moves by exactly 1
    vis = np.ones((3, 6), bool)
    val = np.ones((3, 6), bool)
    got = {tuple(clips.select_tracks(xyz, vis, val, 3, s, moving_fraction=1.0).tolist()) for s in SEEDS}
    assert got == {(0, 1, 2)}


def test_select_does_not_modify_its_inputs():
    xyz, vis, val = _ten_tracks()
    x0, v0, w0 = xyz.copy(), vis.copy(), val.copy()
    clips.select_tracks(xyz, vis, val, 4, 3)
    np.testing.assert_array_equal(xyz, x0)  # (NaN compares equal here)
    np.testing.assert_array_equal(vis, v0)
    np.testing.assert_array_equal(val, w0)


def test_select_cap_zero_keeps_nothing():
    """cap 0 with 8 candidates: more than cap remain, and both the moving share (0 * fraction) and the
    seeded rest are 0. (The converters never pass 0: common.video_clips maps track_cap 0 to None, i.e. no cap.)"""
    xyz, vis, val = _ten_tracks()
    for fraction in (0.0, 0.5, 1.0):
        rows = clips.select_tracks(xyz, vis, val, 0, 7, moving_fraction=fraction)
        assert isinstance(rows, np.ndarray) and rows.dtype == np.int64 and rows.shape == (0,)


@pytest.mark.parametrize("cap", [None, 0, 3])
def test_select_without_tracks_or_without_candidates(cap):
    # no tracks at all
    rows = clips.select_tracks(np.zeros((5, 0, 3)), np.zeros((5, 0), bool), np.zeros((5, 0), bool), cap, 1)
    assert rows.dtype == np.int64 and rows.shape == (0,)
    # tracks, but none valid twice: each valid only at its own frame
    val = np.eye(4, 6, dtype=bool)
    rows = clips.select_tracks(np.random.default_rng(0).normal(size=(4, 6, 3)), np.ones((4, 6), bool), val, cap, 1)
    assert rows.dtype == np.int64 and rows.shape == (0,)
    # a single-frame clip: no track can be valid in two frames
    rows = clips.select_tracks(np.zeros((1, 6, 3)), np.ones((1, 6), bool), np.ones((1, 6), bool), cap, 1)
    assert rows.shape == (0,)
    # valid everywhere but never visible
    rows = clips.select_tracks(np.zeros((4, 6, 3)), np.zeros((4, 6), bool), np.ones((4, 6), bool), cap, 1)
    assert rows.shape == (0,)


def _visible_only_where_invalid():
    """L = 4 frames, N = 4 tracks, built by hand:

    track  visible        valid          visible & valid   eligible
    0      frames 0, 1    frames 2, 3    never             no: visible only where invalid (valid twice)
    1      frames 0-3     frames 1-3     frames 1-3        yes
    2      frames 0, 3    frames 0, 1    frame 0           yes: a visible-and-valid source, another valid frame
    3      frame 3        frames 0-2     never             no: visible only where invalid (valid three times)

    Track 0 moves most (x 0, 0, 50, -50 -> range 100 over its valid frames), track 3 next (y 0, 30, 0 -> 30);
    tracks 1 and 2 move little (1 and 0.5)."""
    L, N = 4, 4
    xyz = np.zeros((L, N, 3))
    visible = np.zeros((L, N), bool)
    valid = np.zeros((L, N), bool)
    visible[[0, 1], 0], valid[[2, 3], 0] = True, True
    xyz[:, 0, 0] = [0.0, 0.0, 50.0, -50.0]
    visible[:, 1], valid[1:, 1] = True, True
    xyz[:, 1, 0] = [0.0, 0.0, 1.0, 0.5]
    visible[[0, 3], 2], valid[[0, 1], 2] = True, True
    xyz[:, 2, 2] = [0.0, 0.5, 9.0, 9.0]  # frames 2, 3 invalid: their 9 must not count
    visible[3, 3], valid[:3, 3] = True, True
    xyz[:, 3, 1] = [0.0, 30.0, 0.0, 0.0]
    return xyz, visible, valid


@pytest.mark.parametrize("cap", [None, 2, 10])
def test_select_ignores_tracks_visible_only_where_invalid(cap):
    """A track visible only in frames where it is invalid has no frame to be a flow source in (clip_tracks
    stores it with visible False everywhere), so it is no candidate however much it moves: with or without
    a cap only tracks 1 and 2 are kept (cap 2, all moving: still 1 and 2, not the big movers 0 and 3)."""
    xyz, vis, val = _visible_only_where_invalid()
    for seed in (0, 5):
        for fraction in (0.5, 1.0):
            rows = clips.select_tracks(xyz, vis, val, cap, seed, moving_fraction=fraction)
            _check_index_array(rows)
            assert rows.tolist() == [1, 2], (cap, seed, fraction, rows)
    # what clip_tracks would store for the rejected rows: never visible
    stored = clips.clip_tracks(xyz, np.zeros((4, 4, 2)), vis, val, np.array([0, 3]))
    assert not any(t.visible.any() for t in stored)


# ---------------------------------------------------------------------------------------------------------
# clip_windows
# ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args, kwargs, want",
    [
        # stride 1: consecutive blocks; a tail of >= min_length (2) frames is kept
        ((10, 4), {}, [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9]]),
        ((8, 4), {}, [[0, 1, 2, 3], [4, 5, 6, 7]]),
        # tail of 1 frame < min_length 2: dropped; kept with min_length 1
        ((9, 4), {}, [[0, 1, 2, 3], [4, 5, 6, 7]]),
        ((9, 4), {"min_length": 1}, [[0, 1, 2, 3], [4, 5, 6, 7], [8]]),
        # tail of 2 < min_length 3: dropped
        ((10, 4), {"min_length": 3}, [[0, 1, 2, 3], [4, 5, 6, 7]]),
        ((11, 4), {"min_length": 3}, [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10]]),
        # fewer frames than one clip: the whole (short) sequence is the tail
        ((3, 8), {}, [[0, 1, 2]]),
        ((1, 8), {}, []),
        ((0, 4), {}, []),
        # length 1 (< min_length): full one-frame clips are not a 'shorter tail', so they are all kept
        ((3, 1), {}, [[0], [1], [2]]),
        # stride 2: clip k, phase p holds k*8 + p + 2j; every frame is in exactly one clip
        ((16, 4, 2), {}, [[0, 2, 4, 6], [1, 3, 5, 7], [8, 10, 12, 14], [9, 11, 13, 15]]),
        # stride 2, 11 frames: the tail block 8..10 splits into phases [8, 10] (kept) and [9] (1 frame, dropped)
        ((11, 4, 2), {}, [[0, 2, 4, 6], [1, 3, 5, 7], [8, 10]]),
        # stride 3, length 2: span 6
        ((12, 2, 3), {}, [[0, 3], [1, 4], [2, 5], [6, 9], [7, 10], [8, 11]]),
    ],
)
def test_clip_windows_hand_computed(args, kwargs, want):
    assert clips.clip_windows(*args, **kwargs) == want


def test_clip_windows_cover_each_frame_once_when_no_tail_is_dropped():
    """'with stride > 1 every frame still lands in exactly one clip': when num_frames is a multiple of
    length * stride, the clips partition range(num_frames), and each clip steps by stride."""
    for length in (1, 2, 3, 5):
        for stride in (1, 2, 4):
            n = 3 * length * stride
            got = clips.clip_windows(n, length, stride)
            flat = [i for c in got for i in c]
            assert sorted(flat) == list(range(n)), (length, stride)
            assert all(len(c) == length and all(b - a == stride for a, b in zip(c, c[1:])) for c in got)
            assert len(got) == 3 * stride


@pytest.mark.parametrize("length, stride", [(0, 1), (4, 0), (-1, 2), (3, -2)])
def test_clip_windows_rejects_non_positive_length_or_stride(length, stride):
    with pytest.raises(ValueError):
        clips.clip_windows(10, length, stride)


# ---------------------------------------------------------------------------------------------------------
# clip_tracks
# ---------------------------------------------------------------------------------------------------------


def test_clip_tracks_slices_rows_casts_and_masks():
    L, N = 2, 4
    xyz = np.arange(L * N * 3, dtype=np.float64).reshape(L, N, 3) + 0.25
    xyz[1, 3] = np.nan  # invalid at t=1 (below), written as 0
    uv = np.arange(L * N * 2, dtype=np.float64).reshape(L, N, 2) + 0.5
    uv[0, 1] = [np.inf, 3.0]  # non-finite uv -> NaN
    visible = np.array([[1, 1, 0, 1], [1, 0, 1, 1]], np.uint8)  # non-bool input
    valid = np.array([[1, 1, 1, 0], [1, 1, 1, 0]], np.uint8)
    rows = np.array([3, 1])  # kept in the given order

    out = clips.clip_tracks(xyz, uv, visible, valid, rows)
    assert isinstance(out, list) and len(out) == L and all(isinstance(t, Tracks) for t in out)
    for t in out:
        assert t.xyz.dtype == np.float32 and t.xyz.shape == (2, 3)
        assert t.uv.dtype == np.float32 and t.uv.shape == (2, 2)
        assert t.visible.dtype == bool and t.valid.dtype == bool

    # t = 0: row 3 invalid (xyz -> 0, visible forced off); row 1 valid and visible
    np.testing.assert_array_equal(out[0].valid, [False, True])
    np.testing.assert_array_equal(out[0].visible, [False, True])
    np.testing.assert_array_equal(out[0].xyz, [[0, 0, 0], [3.25, 4.25, 5.25]])
    np.testing.assert_array_equal(out[0].uv, [[6.5, 7.5], [np.nan, 3.0]])
    # t = 1: row 3 invalid with NaN xyz -> 0; row 1 valid, not visible, xyz and uv kept as they are
    np.testing.assert_array_equal(out[1].valid, [False, True])
    np.testing.assert_array_equal(out[1].visible, [False, False])
    np.testing.assert_array_equal(out[1].xyz, [[0, 0, 0], [15.25, 16.25, 17.25]])
    np.testing.assert_array_equal(out[1].uv, [[14.5, 15.5], [10.5, 11.5]])
    assert np.all(np.isfinite(out[1].xyz))


def test_clip_tracks_with_no_rows():
    out = clips.clip_tracks(
        np.zeros((3, 5, 3)), np.zeros((3, 5, 2)), np.ones((3, 5), bool), np.ones((3, 5), bool), np.array([], np.int64)
    )
    assert len(out) == 3
    for t in out:
        assert t.xyz.shape == (0, 3) and t.uv.shape == (0, 2) and t.visible.shape == (0,) and t.valid.shape == (0,)


# ---------------------------------------------------------------------------------------------------------
# stable_seed
# ---------------------------------------------------------------------------------------------------------


def test_stable_seed_is_63_bit_and_separates_inputs():
    seeds = [clips.stable_seed(0, "scene", c) for c in range(200)]
    assert all(isinstance(s, int) and 0 <= s < 2**63 for s in seeds)
    assert len(set(seeds)) == 200
    assert max(seeds) >= 2**62  # uses the top (63rd) bit, i.e. not a narrower hash
    assert clips.stable_seed(0, "scene", 1) == clips.stable_seed(0, "scene", 1)
    assert clips.stable_seed(0, "scene_a", 1) != clips.stable_seed(0, "scene_b", 1)
    assert clips.stable_seed(1, "scene", 0) != clips.stable_seed(0, "scene", 1)  # order matters
    assert clips.stable_seed("ab", "c") != clips.stable_seed("a", "bc")  # parts are not just concatenated


def test_stable_seed_pinned_values():
    """Regression pin. Existing shards' track selection depends on these values. Worked out outside Python's
    stable_seed: `printf '0\\x1fscene_a\\x1f3' | sha256sum` -> 8b23c17701c0c393..., first 8 bytes read
    little-endian = 0x93c3c00177c1238b, >> 1."""
    assert clips.stable_seed(0, "scene_a", 3) == 0x93C3C00177C1238B >> 1 == 5323782528285315525
    assert clips.stable_seed("kubric", 7) == 0xA0651B31E048B6DE >> 1


def test_stable_seed_does_not_depend_on_python_hash_randomisation():
    code = "from datagen.clips import stable_seed; print(stable_seed(3, 'scene_x', 11), stable_seed('a', 'b'))"
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    outs = set()
    for hs in ("0", "1", "12345"):
        env = dict(os.environ, PYTHONHASHSEED=hs, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
        outs.add(
            subprocess.run(
                [sys.executable, "-c", code], env=env, cwd=root, check=True, capture_output=True, text=True
            ).stdout
        )
    assert len(outs) == 1
    assert outs == {f"{clips.stable_seed(3, 'scene_x', 11)} {clips.stable_seed('a', 'b')}\n"}
