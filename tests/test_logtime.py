"""Tests of estimator_rt.logtime: which frames a replay uses, at what time."""

import math
from types import SimpleNamespace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator_rt.logtime import CONFIRM_FRAMES, MAX_STAMP_S, StampReport, screen

JUMP = 0.1
RESTART = 1.1


def frames(*stamps):
    return [SimpleNamespace(timestamp=t, i=i) for i, t in enumerate(stamps)]


def used(stamps, jump_s=JUMP):
    report = StampReport()
    out = [(number, msg.i, t) for number, msg, t in screen(frames(*stamps), jump_s, report, RESTART)]
    return out, report


def clamped(stamps):
    """The rule offline replay always had: a stamp behind the newest one counts at the newest."""
    out, clock = [], -math.inf
    for i, t in enumerate(stamps):
        clock = max(clock, t)
        out.append((i + 1, i, clock))
    return out


def test_steps_within_jump_pass_as_the_clamping_rule_had_them():
    # merged logs: a few ms out of order; a 0.09 s silence
    stamps = [5.0, 5.001, 4.998, 5.004, 5.003, 5.094, 5.093, 5.1]
    out, report = used(stamps)
    assert out == clamped(stamps)
    assert report.bad == 0 and report.frames == len(stamps) and report.first_bad is None


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_a_non_finite_stamp_is_not_used(bad):
    out, report = used([1.0, 1.004, bad, 1.008])
    assert [i for _, i, _ in out] == [0, 1, 3]
    assert report.nonfinite == 1 and report.bad == 1 and report.frames == 4
    assert report.first_bad[0] == 3 and not math.isfinite(report.first_bad[1])


@pytest.mark.parametrize("bad", [1.7e12, 1.7e18, -1e300, math.nextafter(MAX_STAMP_S, math.inf)])
def test_a_stamp_beyond_max_stamp_is_not_used(bad):
    # epoch ms / ns read as seconds; a grid tick there would not resolve a period
    out, report = used([1.0, 1.004, bad, bad, 1.008])
    assert [i for _, i, _ in out] == [0, 1, 4]
    assert report.out_of_range == 2 and report.nonfinite == 0 and report.first_bad == (3, bad)
    assert used([-MAX_STAMP_S, MAX_STAMP_S - 0.004, MAX_STAMP_S])[1].out_of_range == 0


def test_a_non_finite_first_stamp_leaves_the_rest_of_the_log():
    out, report = used([math.nan, 1.0, 1.004])
    assert out == [(2, 1, 1.0), (3, 2, 1.004)]
    assert report.nonfinite == 1


def test_a_frame_jumping_ahead_alone_is_an_outlier():
    out, report = used([2.0, 2.004, 102.008, 2.012, 2.016])
    assert [t for _, _, t in out] == [2.0, 2.004, 2.012, 2.016]
    assert report.outliers == 1 and report.first_bad == (3, 102.008)


def test_a_burst_jumping_ahead_is_outliers_up_to_confirm_frames():
    ahead = [102.0 + 0.001 * i for i in range(CONFIRM_FRAMES - 1)]
    out, report = used([2.0, 2.004, *ahead, 2.012, 2.016])
    assert [t for _, _, t in out] == [2.0, 2.004, 2.012, 2.016]
    assert report.outliers == CONFIRM_FRAMES - 1 and report.first_bad == (3, 102.0)
    # one more frame there, and the jump is real: the frames coming back are the ones behind
    ahead.append(102.1)
    out, report = used([2.0, 2.004, *ahead, 2.012, 2.016])
    assert [t for _, _, t in out] == [2.0, 2.004, *ahead]
    assert report.outliers == 0 and report.behind == 2


def test_held_frames_keep_the_clamping_rule_and_the_order():
    # after a real 0.5 s silence, merged-log disorder among the held frames is clamped as ever
    stamps = [1.0, 1.5, 1.499, 1.502, 1.501] + [1.504 + 0.004 * i for i in range(CONFIRM_FRAMES)]
    out, report = used(stamps)
    assert out == clamped(stamps) and report.bad == 0


def test_a_jump_the_next_frames_stay_at_is_used():
    out, report = used([2.0, 2.004, 1e5, 1e5 + 0.004, 1e5 + 0.002])
    assert [t for _, _, t in out] == [2.0, 2.004, 1e5, 1e5 + 0.004, 1e5 + 0.004]
    assert report.bad == 0


def test_a_first_frame_ahead_of_the_rest_is_an_outlier_and_one_behind_is_a_jump():
    out, report = used([1.7e9, 0.001, 0.005])
    assert [t for _, _, t in out] == [0.001, 0.005] and report.outliers == 1
    out, report = used([0.0, 1.7e9, 1.7e9 + 0.004])
    assert [t for _, _, t in out] == [0.0, 1.7e9, 1.7e9 + 0.004] and report.bad == 0


def test_a_stamp_far_behind_the_clock_is_not_used():
    out, report = used([10.0, 10.004, 9.8, 0.0, 10.008])
    assert [t for _, _, t in out] == [10.0, 10.004, 10.008]
    assert report.behind == 2 and report.first_bad == (3, 9.8)


def test_a_clock_stepping_back_for_good_keeps_every_frame_after_the_step():
    """Epoch stamps followed by relative ones: before, every frame after the step was dropped."""
    after = [0.5 + 0.004 * i for i in range(CONFIRM_FRAMES + 3)]
    out, report = used([10.0, 10.004, *after])
    assert [n for n, _, _ in out] == list(range(1, len(after) + 3))
    shift = 10.004 + RESTART - 0.5
    assert [t for _, _, t in out][2:] == [t + shift for t in after]
    assert report.bad == 0 and report.steps_back == 1 and report.shift_s == shift
    assert report.first_step_back == (3, 10.004, 0.5) and report.restarts == {3}
    # a second step back, shorter than RESTART, goes on at the clock: one stream, no restart
    again = [0.1 + 0.004 * i for i in range(CONFIRM_FRAMES)]
    out, report = used([10.0, 10.004, *after, *again])
    assert report.bad == 0 and report.steps_back == 2 and len(out) == len(after) + len(again) + 2
    assert out[-len(again)][2] == out[-len(again) - 1][2] and report.restarts == {3}
    start = out[-len(again)][2]
    assert [t for _, _, t in out][-len(again):] == pytest.approx([start + t - 0.1 for t in again])


def test_strays_behind_the_clock_do_not_set_a_step_back():
    """One stray old frame, then the clock's real step back: before the held frames had to agree,
    the stray set the offset and the real ones were dropped, or a jump went unscreened."""
    step = [50.0 + 0.004 * i for i in range(CONFIRM_FRAMES + 5)]
    for stray in (60.0, 40.0):
        out, report = used([100.0, 100.004, stray, *step])
        assert len(out) == 2 + len(step) and report.behind == 1 and report.steps_back == 1
        assert report.first_step_back == (4, 100.004, 50.0)
        assert [t for _, _, t in out][2:] == pytest.approx([100.004 + RESTART + t - 50.0 for t in step])


def test_frames_behind_that_the_log_comes_back_from_or_ends_on_are_not_used():
    behind = [0.5 + 0.004 * i for i in range(CONFIRM_FRAMES - 1)]
    out, report = used([10.0, 10.004, *behind, 10.008])
    assert [t for _, _, t in out] == [10.0, 10.004, 10.008]
    assert report.behind == len(behind) and report.steps_back == 0 and report.first_bad == (3, 0.5)
    out, report = used([10.0, 10.004, *behind])
    assert len(out) == 2 and report.behind == len(behind) and report.steps_back == 0


def test_a_step_back_that_would_move_frames_past_max_stamp_does_not():
    near = MAX_STAMP_S - 0.5
    step = [1.0 + 0.004 * i for i in range(CONFIRM_FRAMES + 3)]
    out, report = used([near, near + 0.004, *step])
    times = [t for _, _, t in out]
    assert all(abs(t) <= MAX_STAMP_S for t in times) and len(times) + report.bad == report.frames
    with pytest.raises(ValueError, match="restart_s"):
        list(screen(frames(1.0), JUMP, StampReport(), JUMP))


def test_frames_coming_back_from_a_long_burst_ahead_are_a_step_back():
    ahead = [102.0 + 0.001 * i for i in range(CONFIRM_FRAMES)]
    back = [2.012 + 0.004 * i for i in range(CONFIRM_FRAMES)]
    out, report = used([2.0, 2.004, *ahead, *back])
    assert len(out) == 2 + len(ahead) + len(back) and report.bad == 0 and report.steps_back == 1


def test_the_last_frame_jumping_alone_is_an_outlier_but_a_lone_frame_is_used():
    out, report = used([1.0, 1.004, 50.0])
    assert [t for _, _, t in out] == [1.0, 1.004] and report.outliers == 1
    out, report = used([50.0])
    assert out == [(1, 0, 50.0)] and report.bad == 0
    out, report = used([math.inf])
    assert out == [] and report.nonfinite == 1 and report.frames == 1


def test_first_bad_is_the_earliest_in_file_order():
    # frame 3 is judged an outlier only when frame 5 arrives, after the nan of frame 4
    out, report = used([1.0, 1.004, 60.0, math.nan, 1.008])
    assert report.outliers == 1 and report.nonfinite == 1 and report.first_bad == (3, 60.0)


def test_warnings_name_counts_and_the_first_place():
    report = StampReport(frames=10, nonfinite=1, outliers=2, first_bad=(151, math.inf))
    report.gap(152, 0.3, 100000.3, 99999.0)
    lines = report.warnings(JUMP, 1.0)
    assert len(lines) == 2
    assert "3 frame(s)" in lines[0] and "frame 151" in lines[0] and "inf" in lines[0]
    assert "1 gap(s)" in lines[1] and "frame 152" in lines[1] and "99999.000 s without ticks" in lines[1]
    report = StampReport(frames=40, steps_back=1, shift_s=11.5, first_step_back=(3, 10.004, 0.5))
    (line,) = report.warnings(JUMP, 1.0)
    assert "stepped back 1 time(s)" in line and "+11.500000 s" in line
    assert "frame 3, stamp 0.5 after 10.004" in line
    assert StampReport(frames=10).warnings(JUMP, 1.0) == []


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                          st.floats(-1.0, 3.0), st.sampled_from([1e5, 1.7e9, -5.0])), max_size=80))
def test_any_stamps_give_a_monotonic_clock_and_an_account_of_every_frame(stamps):
    out, report = used(stamps)
    times = [t for _, _, t in out]
    assert times == sorted(times) and all(abs(t) <= MAX_STAMP_S for t in times)
    assert [n for n, _, _ in out] == sorted({n for n, _, _ in out})
    assert len(out) + report.bad == report.frames == len(stamps)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([-3.0, 0.0, 0.3, 5.0, 1.7e9]),
                          st.integers(CONFIRM_FRAMES + 1, 3 * CONFIRM_FRAMES)), min_size=1, max_size=6),
       st.lists(st.tuples(st.integers(0, 200), st.sampled_from([math.nan, -50.0, 1e5])), max_size=4))
def test_a_log_of_clock_segments_loses_none_of_a_confirmed_segment(segments, strays):
    """Segments longer than CONFIRM_FRAMES of steady 2 ms stamps, each starting at its own base
    (steps back and ahead), with a few stray stamps: times stay monotonic, every frame is
    accounted for, and each segment that starts more than 1 s from every stamp before it (a step
    its frames cannot catch up with) is used whole when no stray is among them."""
    stamps, spans = [], []
    for base, n in segments:
        far = all(abs(base - t) > 1.0 for t in stamps)
        spans.append((len(stamps), len(stamps) + n, far))
        stamps += [base + 0.002 * i for i in range(n)]
    for at, bad in strays:
        stamps.insert(min(at, len(stamps)), bad)
    out, report = used(stamps)
    times = [t for _, _, t in out]
    assert times == sorted(times) and len(out) + report.bad == report.frames == len(stamps)
    if not strays:
        kept = {i for _, i, _ in out}
        for a, b, far in spans[1:]:
            if far:
                assert set(range(a, b)) <= kept
