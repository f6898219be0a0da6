"""The session gate: the action runs with no lease out, new leases wait for it, and neither
side waits without bound."""

from __future__ import annotations

import threading
import time

from app.core.sessiongate import SessionGate


def test_the_action_runs_once_the_leases_are_back_and_new_leases_wait_for_it():
    gate = SessionGate(wait_s=5.0, min_interval_s=0.0)
    events: list[str] = []
    leased, release = threading.Event(), threading.Event()

    def session_out() -> None:
        with gate.lease():
            leased.set()
            release.wait(5.0)
            events.append("first session ends")

    first = threading.Thread(target=session_out)
    first.start()
    leased.wait(5.0)

    def action() -> None:
        time.sleep(0.2)  # a new lease asked for meanwhile must not start before this ends
        events.append("action")

    drain = threading.Thread(target=lambda: events.append(f"drained {gate.drained(action)}"))
    drain.start()
    while not gate._draining:
        time.sleep(0.005)

    def new_session() -> None:
        with gate.lease():
            events.append("new session")

    late = threading.Thread(target=new_session)
    late.start()
    time.sleep(0.1)
    assert events == [], f"nothing may run while the first session is out: {events}"
    release.set()
    for thread in (first, drain, late):
        thread.join(5.0)
    assert events == ["first session ends", "action", "drained True", "new session"], events


def test_a_drain_gives_up_on_a_session_that_does_not_end_and_never_blocks_its_holder():
    gate = SessionGate(wait_s=0.3, min_interval_s=0.0)
    ran: list[str] = []
    with gate.lease():
        drain = threading.Thread(target=lambda: ran.append(str(gate.drained(lambda: None))))
        drain.start()
        while not gate._draining:
            time.sleep(0.005)
        started = time.monotonic()
        with gate.lease():  # a session inside a session: its thread holds a lease already
            inner_wait_s = time.monotonic() - started
        drain.join(5.0)
    assert inner_wait_s < 0.2, f"the holder's own second lease waited {inner_wait_s:.2f} s"
    assert ran == ["False"], f"the drain must give up after wait_s, without the action: {ran}"
    assert gate.drained(lambda: ran.append("now")) and ran[-1] == "now", "once the lease is back"


def test_drains_are_spaced_by_the_minimum_interval():
    gate = SessionGate(wait_s=1.0, min_interval_s=60.0)
    runs: list[int] = []
    assert gate.drained(lambda: runs.append(1)) is True
    assert gate.drained(lambda: runs.append(2)) is False, "a second drain within the interval"
    gate.drain_soon(lambda: runs.append(3))
    time.sleep(0.1)
    assert runs == [1], f"only the first drain ran: {runs}"
