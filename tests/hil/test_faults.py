"""Each fault of the reference controller, in lockstep, gives exactly the expected counters, holds and trip."""
from __future__ import annotations

import numpy as np
import pytest

from .conftest import PARAMS, controller, run_hil, shm_url, udp_url

LO = PARAMS / "pid_runup_low_speed.toml"
TICKS = 1_200
FAST = {"lockstep_timeout_s": 0.15}   # a missing answer costs this much wall time in lockstep


def _run(fault: list[str], url=None, ticks=TICKS, extra=(), **settings):
    url = url or shm_url()
    args = [a for f in fault for a in ("--fault", f)] + list(extra)
    with controller(url, LO, *args) as proc:
        duty, res = run_hil("smoke.toml", url, ticks, **{**FAST, **settings})
    return duty, res, proc


def _only(h: dict, **expected):
    """The listed counters have these values and every other fault counter is zero."""
    keys = ("late", "missing", "stale", "duplicate", "malformed", "bad_crc", "wrong_session", "wrong_sender",
            "future", "holds", "zeroed", "watchdog_trips", "rearms")
    got = {k: h[k] for k in keys}
    want = {k: expected.get(k, 0) for k in keys}
    assert got == want


def test_drop_holds_the_last_duty_then_zeroes_it(reference_runs):
    ref, _, _ = reference_runs("smoke.toml", TICKS)
    duty, res, proc = _run(["drop@600:3"])
    h = res.hil
    _only(h, missing=3, holds=2, zeroed=1)
    assert h["longest_miss_run"] == 3 and h["on_time"] == TICKS - 3
    # ticks 600 and 601 hold tick 599's duty, tick 602 applies zero; before the drop the run is the reference
    np.testing.assert_array_equal(duty[:600], ref[:600])
    np.testing.assert_array_equal(duty[600], duty[599])
    np.testing.assert_array_equal(duty[601], duty[599])
    np.testing.assert_array_equal(duty[602], 0)
    assert "injected 3 drops" in proc.report


def test_corrupt_crc_is_discarded_and_counted():
    _, res, _ = _run(["corrupt@300:2"])
    _only(res.hil, bad_crc=2, missing=2, holds=2)


def test_duplicate_is_discarded_and_counted(reference_runs):
    ref, _, _ = reference_runs("smoke.toml", TICKS)
    duty, res, _ = _run(["duplicate@300:4"])
    _only(res.hil, duplicate=4)
    np.testing.assert_array_equal(duty, ref)   # a duplicate is never applied


def test_answer_of_an_old_tick_is_stale():
    _, res, _ = _run(["old@300:2:3"])
    _only(res.hil, stale=2, missing=2, holds=2)


def test_delayed_answer_is_applied_at_the_next_pwm_update():
    _, res, _ = _run(["delay@300:1:1"])
    h = res.hil
    _only(h, missing=1, holds=1, late=1)
    assert h["loop_delay_ticks"]["applied_one_tick_late"] == 1
    assert h["loop_delay_ticks"]["applied_in_own_tick"] == TICKS - 1


def test_answer_from_another_address_is_discarded():
    _, res, _ = _run(["sender@300:2"], url=udp_url())
    _only(res.hil, wrong_sender=2, missing=2, holds=2)


def test_watchdog_trips_and_the_controller_rearms():
    """Six answers dropped: the 4th missing in a row (tick 603) trips; the controller asks for a re-arm on
    its 3rd tripped sample (tick 606) and the amplifier runs again."""
    _, res, _ = _run(["drop@600:6"], extra=["--rearm-after", "3"], trip_ticks=4)
    h = res.hil
    _only(h, missing=6, holds=2, zeroed=4, watchdog_trips=1, rearms=1)
    assert h["first_trip_tick"] == 603 and h["tripped_ticks"] == 3
    events = [e for e in res.run.events if e[1] == "fault"]
    assert [e[0] for e in events] == [604]   # the kernel trips the amplifier from the next tick on


@pytest.mark.parametrize("transport", ["shm", "udp"])
def test_controller_that_stops_answering_trips_then_is_lost(transport):
    """From tick 500 no answers: the 5th missing in a row (tick 504) trips the amplifier; after 0.65 s of
    waiting in all (time-outs of 0.1 s) the controller is lost and the run ends after that tick."""
    url = shm_url() if transport == "shm" else udp_url()
    _, res, _ = _run(["stop@500"], url=url, trip_ticks=5, vanish_s=0.65, lockstep_timeout_s=0.1)
    h = res.hil
    assert res.exit_code == 2 and "is lost" in res.message
    assert h["first_trip_tick"] == 504 and h["watchdog_trips"] == 1
    assert h["stop_reason"] == "controller lost" and h["on_time"] == 500
    assert 505 <= h["stop_tick"] <= 507 and h["missing"] == h["stop_tick"] - 500
    assert res.run.summary["sim_time_s"] == pytest.approx((h["stop_tick"] + 1) * 25e-6)
