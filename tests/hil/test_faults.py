"""Each fault of the reference controller, in lockstep, gives exactly the expected counters, holds and trip.

One run carries the faults that leave the amplifier running, each in its own window of ticks; its
per-tick trace tells which tick did what. The trip, the re-arm and the lost controller run apart.
"""
from __future__ import annotations

import numpy as np
import pytest

from .conftest import PARAMS, controller, run_hil, shm_url, udp_url

LO = PARAMS / "pid_runup_low_speed.toml"
TICKS = 900
FAST = {"lockstep_timeout_s": 0.15}   # a missing answer costs this much wall time in lockstep
ON, LATE, HELD, ZEROED, TRIPPED = 1, 2, 4, 8, 16
FAULTS = ["drop@200:3", "corrupt@300:2", "duplicate@400:4", "old@500:2:3", "delay@600:1:1", "sender@700:2"]


def _run(fault: list[str], url=None, ticks=TICKS, extra=(), **settings):
    url = url or shm_url()
    args = [a for f in fault for a in ("--fault", f)] + list(extra)
    with controller(url, LO, *args) as proc:
        duty, res = run_hil("smoke.toml", url, ticks, **{**FAST, **settings})
    return duty, res, proc


@pytest.fixture(scope="module")
def faulted(reference_runs):
    ref, _, _ = reference_runs("smoke.toml", TICKS)
    duty, res, proc = _run(FAULTS, url=udp_url())
    return ref, duty, res, res.collector.flags, proc.report


def _window(flags, first, n):
    return [int(f) for f in flags[first:first + n]]


def test_counters_of_all_faults_together(faulted):
    _, _, res, flags, report = faulted
    h = res.hil
    want = {"missing": 3 + 2 + 2 + 1 + 2, "holds": 2 + 2 + 2 + 1 + 2, "zeroed": 1, "bad_crc": 2, "duplicate": 4,
            "stale": 2, "late": 1, "wrong_sender": 2, "malformed": 0, "wrong_session": 0, "future": 0,
            "watchdog_trips": 0, "rearms": 0, "longest_miss_run": 3}
    assert {k: h[k] for k in want} == want
    assert h["on_time"] == TICKS - want["missing"]
    assert int((flags == ON).sum()) == TICKS - want["missing"] - 1   # and the tick with the late answer: ON|LATE
    assert ("injected 3 drops, 1 delays, 2 corrupt CRCs, 4 duplicates, 2 old ticks, 2 from another address"
            in report)


def test_drop_holds_the_last_duty_then_zeroes_it(faulted):
    ref, duty, _, flags, _ = faulted
    assert _window(flags, 199, 5) == [ON, HELD, HELD, ZEROED, ON]
    np.testing.assert_array_equal(duty[:200], ref[:200])   # before the first fault: the in-process run
    np.testing.assert_array_equal(duty[200], duty[199])
    np.testing.assert_array_equal(duty[201], duty[199])
    np.testing.assert_array_equal(duty[202], 0)


def test_corrupt_crc_old_tick_and_other_sender_are_missing_answers(faulted):
    _, _, _, flags, _ = faulted
    for first in (300, 500, 700):
        assert _window(flags, first - 1, 4) == [ON, HELD, HELD, ON]


def test_duplicates_are_never_applied(faulted):
    """The duplicate of tick k arrives during tick k+1 and is discarded: tick k+1 applies its own answer."""
    _, _, res, flags, _ = faulted
    assert _window(flags, 400, 5) == [ON] * 5
    assert res.hil["loop_delay_ticks"]["older"] == 0


def test_delayed_answer_is_applied_at_the_next_pwm_update(faulted):
    _, _, res, flags, _ = faulted
    assert _window(flags, 600, 2) == [HELD, ON | LATE]
    assert res.hil["loop_delay_ticks"]["applied_one_tick_late"] == 1


def test_watchdog_trips_and_the_controller_rearms():
    """Six answers dropped: the 4th missing in a row (tick 603) trips; the controller asks for a re-arm on
    its 3rd tripped sample (tick 606) and the amplifier runs again."""
    _, res, _ = _run(["drop@600:6"], ticks=700, extra=["--rearm-after", "3"], trip_ticks=4)
    h = res.hil
    assert (h["missing"], h["holds"], h["zeroed"], h["watchdog_trips"], h["rearms"]) == (6, 2, 4, 1, 1)
    assert h["first_trip_tick"] == 603 and h["tripped_ticks"] == 3
    assert _window(res.collector.flags, 599, 9) == [ON, HELD, HELD, ZEROED, ZEROED | TRIPPED, ZEROED | TRIPPED,
                                                    ZEROED | TRIPPED, ON, ON]
    events = [e for e in res.run.events if e[1] == "fault"]
    assert [e[0] for e in events] == [604]   # the kernel trips the amplifier from the next tick on


@pytest.mark.parametrize("transport", ["shm", "udp"])
def test_controller_that_stops_answering_trips_then_is_lost(transport):
    """From tick 500 no answers: the 5th missing in a row (tick 504) trips the amplifier; after 0.65 s of
    waiting in all (time-outs of 0.1 s) the controller is lost and the run ends after that tick."""
    url = shm_url() if transport == "shm" else udp_url()
    _, res, _ = _run(["stop@500"], url=url, ticks=600, trip_ticks=5, vanish_s=0.65, lockstep_timeout_s=0.1)
    h = res.hil
    assert res.exit_code == 2 and "is lost" in res.message
    assert h["first_trip_tick"] == 504 and h["watchdog_trips"] == 1
    assert h["stop_reason"] == "controller lost" and h["on_time"] == 500
    assert 505 <= h["stop_tick"] <= 507 and h["missing"] == h["stop_tick"] - 500
    assert res.run.summary["sim_time_s"] == pytest.approx((h["stop_tick"] + 1) * 25e-6)
