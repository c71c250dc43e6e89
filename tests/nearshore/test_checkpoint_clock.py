"""When the run loops write their checkpoints (nearshore.run_books.CheckpointClock): every N steps,
and/or at the first step that reaches each multiple of an interval of simulated time."""
import pytest

from nearshore.run_books import CheckpointClock


def _hits(clock, times):
    return [t for step, t in enumerate(times, start=1) if clock.due(step, t)]


def test_interval_checkpoints_fall_on_the_first_step_at_or_past_each_multiple():
    times = [0.03 * k for k in range(1, 12)]          # 0.03 ... 0.33, no step lands on 0.1
    assert _hits(CheckpointClock(seconds=0.1), times) == pytest.approx([0.12, 0.21, 0.30])
    # a step that lands on the multiple (the run loop's landings) takes it there, once
    assert _hits(CheckpointClock(seconds=0.05), [0.05, 0.07, 0.1, 0.1 + 1e-15, 0.15]) == \
        pytest.approx([0.05, 0.1, 0.15])


def test_a_restarted_clock_counts_from_its_start_time_and_resumes_after_t():
    c = CheckpointClock(seconds=0.05, start_time=6.76, t=6.86)       # resumed at 6.86 = start + 0.10
    assert c.next_t == pytest.approx(6.91)
    assert _hits(c, [6.88, 6.91, 6.93]) == pytest.approx([6.91])


def test_steps_and_seconds_together_and_off():
    c = CheckpointClock(steps=2, seconds=1.0)
    # even steps, and step 3 (1.05 s, the first past 1 s); step 6 (2.1 s) is both
    assert [s for s in range(1, 7) if c.due(s, 0.35 * s)] == [2, 3, 4, 6]
    off = CheckpointClock()
    assert not off.on and not any(off.due(s, s * 10.0) for s in range(1, 5))
    with pytest.raises(ValueError, match="checkpoint_interval"):
        CheckpointClock(seconds=0.0)
