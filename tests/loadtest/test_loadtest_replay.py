"""The bots replay the continuous scripts' first REPLAY_S, encoded before the run
(bots.Worker.replay): what goes on the wire must be what the script and the encoder give
live, in the first period and, shifted by REPLAY_S, in every later one. The replay rests
on the script being periodic in REPLAY_S; a change of its frequencies fails here."""

from __future__ import annotations

import itertools
import math

import pytest

from mien_client.scripts import continuous
from mien_loadtest.bots import REPLAY_S, Avatar, Wired, Worker, _script
from mien_loadtest.wire import Ws13State, mien_update

HZ = 30.0


def replayed(target: str, script: str, seed: int, n: int) -> list[Wired]:
    worker = Worker({"target": target, "script": script, "tick_hz": HZ})
    events = _script(script, seed, HZ)
    av = Avatar(7, events, 0.0)
    out = list(itertools.islice(worker.replay(av, events, HZ), n))
    assert all(isinstance(w, Wired) for w in out)
    return out  # type: ignore[return-value]


@pytest.mark.parametrize("script", ["continuous", "continuous-tracking"])
def test_the_first_period_is_the_scripts_own_bytes(script: str) -> None:
    per = round(REPLAY_S * HZ)
    live = list(itertools.islice(_script(script, 11, HZ), per + 1))
    got = replayed("mien", script, 11, per + 1)
    assert [w.t for w in got] == [ev.t for ev in live]
    assert [w.data for w in got] == [mien_update(7, ev.fields) for ev in live]


def test_later_periods_repeat_it_shifted_by_replay_s() -> None:
    per = round(REPLAY_S * HZ)
    got = replayed("mien", "continuous", 3, 3 * per + 1)
    first = got[1 : per + 1]
    for k in (1, 2):
        again = got[1 + k * per : 1 + (k + 1) * per]
        assert [w.data for w in again] == [w.data for w in first]
        assert all(
            math.isclose(b.t, a.t + k * REPLAY_S, abs_tol=1e-9)
            for a, b in zip(first, again, strict=True)
        )
    ticks = [w.t for w in got]
    assert all(
        math.isclose(b - a, 1 / HZ, abs_tol=1e-9) for a, b in itertools.pairwise(ticks)
    )  # one update a tick across the seams, none doubled or missing
    # the first event (it alone sets the gaze speed) goes once, not every period
    assert sum(1 for w in got if w.data == got[0].data) == 1


def test_the_scripts_sinusoids_repeat_every_replay_s() -> None:
    """All but the saccades: eyelids, head, expression blend and wrinkle at tick k and
    k + REPLAY_S * HZ are the same values."""
    per = round(REPLAY_S * HZ)
    evs = list(itertools.islice(continuous(5, tick_hz=HZ), 2 * per + 1))
    for k in range(1, per + 1, 37):
        a, b = evs[k].fields, evs[k + per].fields
        assert a.eyes == pytest.approx(b.eyes, abs=1e-9), k
        assert a.head == pytest.approx(b.head, abs=1e-9), k
        assert a.expressions is not None and b.expressions is not None
        assert [w for _, w in a.expressions] == pytest.approx([w for _, w in b.expressions])
        assert a.wrinkle == pytest.approx(b.wrinkle, abs=1e-9), k


def test_a_stateful_encoder_is_fed_in_order() -> None:
    """The 13-byte peer's messages carry the whole state (the gaze speed of the first
    event too): encoded in the script's order, as live."""
    per = round(REPLAY_S * HZ)
    live_state = Ws13State()
    script = itertools.islice(continuous(2, tick_hz=HZ), per + 1)
    live = [live_state.message(7, ev.fields) for ev in script]
    got = replayed("batching", "continuous", 2, per + 1)
    assert [w.data for w in got] == live


def test_a_rate_with_no_whole_period_is_encoded_live() -> None:
    worker = Worker({"target": "mien", "script": "continuous", "tick_hz": 29.97})
    events = continuous(1, tick_hz=29.97)
    av = Avatar(7, events, 0.0)
    assert worker.replay(av, events, 29.97) is events
