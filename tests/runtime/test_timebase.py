"""The daemon's time (`runtime.timebase`): a virtual clock runs its events in time order at
their times while it sleeps, periodic events without drift; work on it runs inline, ready a
modelled latency later; the wall's runs it in a thread."""

from __future__ import annotations

import pytest

from mobile_arm.runtime.timebase import VirtualClock, WallTime


def test_events_run_in_time_order_at_their_times() -> None:
    clock = VirtualClock(10.0)
    seen: list[tuple[str, float]] = []
    clock.at(10.3, lambda: seen.append(("b", clock.now())))
    clock.at(10.1, lambda: seen.append(("a", clock.now())))
    clock.at(10.3, lambda: seen.append(("c", clock.now())))  # a tie: in the order scheduled
    clock.sleep(0.2)
    assert seen == [("a", 10.1)] and clock.now() == pytest.approx(10.2)
    clock.sleep(0.5)
    assert [s[0] for s in seen] == ["a", "b", "c"] and seen[1][1] == 10.3
    assert clock.now() == pytest.approx(10.7)


def test_periodic_events_keep_their_period_and_stop_when_told() -> None:
    clock = VirtualClock()
    times: list[float] = []

    def tick() -> bool:
        times.append(clock.now())
        return len(times) < 1000
    clock.every(0.002, tick)
    clock.sleep(10.0)
    assert len(times) == 1000 and times[-1] == pytest.approx(999 * 0.002, abs=1e-12)
    with pytest.raises(ValueError):
        clock.every(0.0, tick)


def test_an_event_may_not_sleep() -> None:
    clock = VirtualClock()
    clock.at(0.1, lambda: clock.sleep(1.0))
    with pytest.raises(RuntimeError, match="may not sleep"):
        clock.sleep(1.0)


def test_work_runs_inline_ready_after_its_latency() -> None:
    clock = VirtualClock()
    job = clock.start(lambda: 42, "work", 0.25)
    assert job.alive() and job.result() == 42
    clock.sleep(0.24)
    assert job.alive()
    clock.sleep(0.02)
    assert not job.alive()

    def fail() -> int:
        raise KeyError("boom")
    with pytest.raises(KeyError):
        clock.start(fail, "work", 0.0).result()


def test_wall_time_runs_work_in_a_thread() -> None:
    wall = WallTime()
    job = wall.start(lambda: "done", "work", 99.0)
    assert job.result() == "done" and not job.alive()
    t0 = wall.now()
    wall.sleep(-1.0)  # a negative sleep is none
    assert wall.now() - t0 < 0.5
