"""The tick inbox: inputs held by the tick that consumes them, fed by zenoh callbacks.

Callbacks decode and check only; garbage is counted, logged (rate-limited) and dropped. The main
thread takes a tick once it holds every input the schedule says is due (lockstep), or the newest
inputs at the newest clock tick it runs at (realtime; an input taken at another's stamp, the
mapper's estimate at its scan's, is looked up there)."""

from __future__ import annotations

import bisect
import threading
import time

from zenav.common.errors import CodecError, ConfigError, MessageRejected
from zenav.common.protocol import codec, messages
from zenav.common.protocol.clock import ns_to_tick
from zenav.common.protocol.codec import decode
from zenav.common.protocol.topics import TOPICS, Input, due_inputs, inputs_of, runs_at
from zenav.common.runtime.logs import RateLimitedLog

FUTURE_WINDOW_TICKS = 600  # a stamp this far ahead of the tick being handled is bogus
GIVE_UP_AFTER_S = 5.0  # [s] wall: an overtaken tick is handled without what is still missing
# [s] wall: a lagged input the sim itself waits for (cmd_vel of k-1), still missing this long after
# the rest of tick k came, never comes: the sim's watchdog braked k-1 without it
SKIPPED_AFTER_S = 1.0
# a payload longer than this that repeats the previous one but for its stamp is not decoded again
REPEAT_MIN_BYTES = 256
# realtime: a process whose input is taken at another's stamp (the mapper's estimate at its scan's
# stamp) waits this long for it, then takes the nearest held if that is within MATCH_MAX_OFF_TICKS,
# else drops the scan (a pose another tick's is what smeared the maps); a matched topic's messages
# are kept MATCH_HISTORY_TICKS back for the lookup
MATCH_WAIT_S = 0.05
MATCH_MAX_OFF_TICKS = 1
MATCH_HISTORY_TICKS = 60
# [ms] edges of the wait histograms: 10 us to 100 s, 20 bins a decade (a bin 12 % wide), so a long
# run's wait figures take constant memory
WAIT_EDGES_MS = [10 ** (e / 20) for e in range(-40, 101)]


class Inbox:
    """Holds decoded inputs by the tick that consumes them; thread-safe, fed by zenoh callbacks."""

    def __init__(self, process: str, inputs: list[Input], realtime: bool, drops: RateLimitedLog,
                 clock_waited: bool = True):
        """`clock_waited` False (lockstep, a process whose unlagged inputs mark its every tick:
        topics.marks_ticks): the clock comes only when sent again, and the first scheduled input
        (by its stamp, lagged or not) fixes where the process joins, as the first clock does
        otherwise; the newest stamp of them tells how far the run has gone."""
        self.process, self.inputs, self.realtime, self.drops = process, inputs, realtime, drops
        self.clock_waited = clock_waited
        self._waited = [i for i in inputs if clock_waited or i.topic != "clock"]
        # the topics whose stamps tell which tick the run is at (the clock, or what stands in for it)
        self._marks = {"clock"} | ({i.topic for i in inputs if not i.latched} if not clock_waited else set())
        self._by_topic: dict[str, list[Input]] = {}
        for i in inputs:
            self._by_topic.setdefault(i.topic, []).append(i)
        self._cv = threading.Condition()
        self._held: dict[tuple[str, int], object] = {}
        self._latched: dict[str, object] = {}
        self._latest: dict[str, tuple[int, object]] = {}
        # realtime: the inputs taken at another's stamp, the recent messages of their topics by tick,
        # and the tick of each such anchor's message last handed over
        self._matched = [i for i in inputs if i.at_stamp_of]
        self._history: dict[str, dict[int, object]] = {i.topic: {} for i in self._matched}
        self._anchored: dict[str, int] = {i.at_stamp_of: -1 for i in self._matched}
        unlagged_inputs = {i.topic for i in inputs if i.lag == 0 and not i.latched}
        for i in self._matched:
            if i.topic not in unlagged_inputs or i.at_stamp_of not in unlagged_inputs:
                raise ConfigError(f"{process}: input {i.topic} taken at the stamp of {i.at_stamp_of}: "
                                  "both must be unlagged scheduled inputs")
        # (anchor tick, when take_latest first found its matched inputs missing at its stamp)
        self._match_since: tuple[int, float] = (-1, 0.0)
        self._due = -1  # realtime: the newest clock tick at which this process runs
        self.first_tick: int | None = None  # the tick this process joined at (its first clock)
        self._newest_clock = -1
        self._waiting_since: tuple[int, float] = (-1, 0.0)
        unlagged = {i.topic for i in inputs if i.lag == 0}
        sim_waits = {i.topic for i in inputs_of("sim")}
        self._skippable = {i.topic for i in inputs if i.lag > 0 and i.topic in sim_waits} - unlagged
        self._rest_since: tuple[int, float] = (-1, 0.0)  # (tick, when all but those were held)
        self.next_tick = 0  # every tick below this one is handled
        self.last_handled = -1
        self._resend = False
        self._want: tuple | None = None  # (tick, names, latched names) take() waits for
        self._completed_by: str | None = None  # the input that completed the tick take() waits for
        # lockstep: wall ms from asking for a tick to holding all of it, by the input that came last
        # ("held": all were there already), as [ticks, total ms, max ms, histogram over
        # WAIT_EDGES_MS]; what a process waits on, for the stats and the bench
        self.waits: dict[str, list] = {}

    def callback(self, topic_name: str):
        msgtype = TOPICS[topic_name].msgtype
        specs = self._by_topic[topic_name]
        # the plan and the costmap come again and again with only the stamp changed: such a
        # payload is not decoded (nor checked) again, the previous message is re-stamped
        repeats = topic_name != "clock"
        # (payload after the stamp, its message), replaced as one: a runtime of several threads
        # (a user's ZENOH_RUNTIME) may run two of these callbacks at once
        last: list = [(None, None)]

        def on_payload(raw: bytes) -> None:
            peeked = codec.peek_stamp_ns(raw)
            if peeked is not None and not self._wanted(topic_name, specs, ns_to_tick(peeked)):
                return  # lockstep: a tick this process does not handle (mapper, planner: 5 in 6)
            cacheable = repeats and peeked is not None and len(raw) > REPEAT_MIN_BYTES
            try:
                held_payload, held_msg = last[0]
                if cacheable and raw[12:] == held_payload:
                    msg = messages.restamped(held_msg, peeked)
                else:
                    msg = decode(raw, msgtype)
                    bad = messages.non_finite_field(msg, msgtype)
                    if bad:
                        self.drops.drop(topic_name, f"non-finite {bad}")
                        return
                    if cacheable:
                        last[0] = (raw[12:], msg)
                tick = ns_to_tick(messages.stamp_ns(msg))
            except (CodecError, MessageRejected, AttributeError, TypeError) as exc:
                self.drops.drop(topic_name, str(exc))
                return
            self._store(topic_name, specs, tick, msg)

        return on_payload

    def _wanted(self, topic_name: str, specs: list[Input], tick: int) -> bool:
        """False only for a lockstep input, on its schedule, that no tick still to be handled takes
        (read without the lock: next_tick only grows, so a stale value only keeps more)."""
        if self.realtime or topic_name == "clock" or specs[0].latched or not TOPICS[topic_name].due(tick):
            return True  # off-schedule stamps go on to be counted as drops
        if self.first_tick is not None and tick > self.next_tick + FUTURE_WINDOW_TICKS:
            return True  # bogus: counted as a drop once decoded
        return any(self._takes(tick + s.lag) for s in specs)

    def _takes(self, k: int) -> bool:
        """Tick k is one this process handles and has not handled yet (it may not have joined)."""
        return (self.first_tick is None or k >= self.next_tick) and runs_at(self.process, k)

    def _store(self, topic_name: str, specs: list[Input], tick: int, msg) -> None:
        with self._cv:
            if specs[0].latched:
                self._latched[topic_name] = msg
                self._note_completion(topic_name)
                self._cv.notify_all()  # rare (goals); and take_latest waits on it too
                return
            if self.realtime:
                self._store_newest(topic_name, tick, msg)
                return
            if not TOPICS[topic_name].due(tick):
                self.drops.drop(topic_name, f"stamp of tick {tick} is off its schedule")
                return
            joined = False
            if self.first_tick is None and topic_name in self._marks:
                # the first clock (or, without the clock, the first scheduled input) fixes where
                # this process joins the run: 0 at a fresh start, the current tick after a restart
                # (the sim re-sends the tick it is waiting on)
                self.first_tick = self.next_tick = tick
                joined = True
            base = self.next_tick if self.first_tick is not None else tick
            if tick > base + FUTURE_WINDOW_TICKS:
                self.drops.drop(topic_name, f"stamp of tick {tick} is from the future (handling {base})")
                return
            repeated = topic_name == "clock" and tick <= self._newest_clock
            if topic_name in self._marks:
                self._newest_clock = max(self._newest_clock, tick)
            if repeated and self.last_handled >= 0:
                # the sim re-sent a tick: someone is still waiting, maybe on our last output (a
                # lagged one too); re-sending it is harmless, receivers keep the first copy
                self._resend = True
            if topic_name == "clock" and not self.clock_waited:
                specs = ()  # it marks a tick and asks for re-sends; nothing waits for it
            for spec in specs:
                k = tick + spec.lag
                if self._takes(k):
                    # first valid message wins: a re-send is identical, a late forgery is ignored
                    self._held.setdefault((topic_name, k), msg)
            # the main thread is woken only when the tick it waits for is complete (or it waits to
            # join): not once per input, each wake-up costs a GIL hand-over
            if joined or self._complete(self._want):
                self._note_completion(topic_name)
                self._cv.notify_all()

    def _note_completion(self, topic_name: str) -> None:
        """`topic_name` came last for the tick take() asks for, if it completed it (call with the lock)."""
        if self._want is not None and self._completed_by is None and self._complete(self._want):
            self._completed_by = topic_name

    def _store_newest(self, topic_name: str, tick: int, msg) -> None:
        """Realtime: keep the newest message per topic; one stamped far ahead of the newest clock
        (or of the tick the owner said it is at) is bogus (call with the lock)."""
        if topic_name == "clock":
            self._newest_clock = max(self._newest_clock, tick)
            if runs_at(self.process, tick):
                self._due = max(self._due, tick)
        elif self._newest_clock >= 0 and tick > self._newest_clock + FUTURE_WINDOW_TICKS:
            self.drops.drop(topic_name, f"stamp of tick {tick} is from the future (at {self._newest_clock})")
            return
        history = self._history.get(topic_name)
        if history is not None:
            history[tick] = msg
            if next(iter(history)) < tick - MATCH_HISTORY_TICKS:  # the first kept is the oldest come
                for old in [k for k in history if k < tick - MATCH_HISTORY_TICKS]:
                    del history[old]
        if tick >= self._latest.get(topic_name, (-1,))[0]:
            self._latest[topic_name] = (tick, msg)
            self._cv.notify_all()

    def start_at(self, tick: int) -> None:
        """Join at `tick` without waiting for a clock: the sim, which owns the clock."""
        with self._cv:
            self.first_tick = self.next_tick = tick
            self._cv.notify_all()

    def at_tick(self, tick: int) -> None:
        """Realtime, for the clock's owner: the tick it is at, which stamps from the future are
        judged against."""
        with self._cv:
            self._newest_clock = max(self._newest_clock, tick)

    def newest(self, topic_name: str) -> tuple[int, object] | None:
        """Realtime: the newest valid message of a topic and its tick, or None before the first."""
        with self._cv:
            return self._latest.get(topic_name)

    def _complete(self, want) -> bool:
        """Every input of want = (tick, scheduled names, latched names) held (call with the lock)."""
        if want is None:
            return False
        tick, needed, latched = want
        return all((n, tick) in self._held for n in needed) and all(n in self._latched for n in latched)

    def newest_tick(self) -> int:
        """The newest tick the run is known to have reached: the newest stamp of the inputs that
        mark ticks (the clock, or what stands in for it); -1 before any."""
        with self._cv:
            return self._newest_clock

    def wait_first_tick(self, timeout_s: float) -> int | None:
        with self._cv:
            self._cv.wait_for(lambda: self.first_tick is not None, timeout_s)
            return self.first_tick

    def take(self, tick: int, timeout_s: float) -> dict | None:
        """The inputs of `tick` once all are held (lockstep), else None after `timeout_s`.

        When the sim has already moved past `tick` (it gave up waiting, so a producer died) and the
        inputs have been incomplete for GIVE_UP_AFTER_S, the tick is handed over with what is held
        and the missing names under "_missing": a dead producer never stalls its consumers.
        """
        needed = due_inputs(self._waited, tick, since=self.first_tick or 0)
        latched = [i.topic for i in self.inputs if i.latched]
        with self._cv:
            if self._waiting_since[0] != tick:
                self._waiting_since = (tick, time.monotonic())
                self._completed_by = None
            # kept between the short takes of one tick, so what completes it meanwhile is noted
            want = self._want = (tick, needed, latched)
            ready = self._cv.wait_for(lambda: self._complete(want), timeout_s)
            if ready:
                self._want = None
                self._count_wait(self._completed_by or "held", (time.monotonic() - self._waiting_since[1]) * 1e3)
            missing = []
            if not ready:
                overtaken = self._newest_clock > tick
                given_up = overtaken and time.monotonic() - self._waiting_since[1] >= GIVE_UP_AFTER_S
                if not given_up and not self._skipped(tick, needed, latched):
                    return None
                missing = [n for n in needed if (n, tick) not in self._held]
                missing += [n for n in latched if n not in self._latched]
                self._want = None
            out = {n: self._held.pop((n, tick)) for n in needed if (n, tick) in self._held}
            out.update({n: self._latched[n] for n in latched if n in self._latched})
            if missing:
                out["_missing"] = missing
            for key in [k for k in self._held if k[1] <= tick]:
                del self._held[key]
            self.last_handled = tick
            self.next_tick = tick + 1
            return out

    def _count_wait(self, name: str, ms: float) -> None:
        w = self.waits.setdefault(name, [0, 0.0, 0.0, [0] * (len(WAIT_EDGES_MS) + 1)])
        w[0] += 1
        w[1] += ms
        w[2] = max(w[2], ms)
        w[3][bisect.bisect_left(WAIT_EDGES_MS, ms)] += 1

    def wait_figures(self) -> dict[str, dict[str, float]]:
        """Per input that came last: ticks, the wall wait's total and max, and its p50 / p99 as the
        upper edge of their histogram bin (within 12 %, never above the max)."""

        def quantile(w, q: float) -> float:
            seen, rank = 0, q * w[0]
            for i, n in enumerate(w[3]):
                seen += n
                if seen >= rank and n:
                    return min(WAIT_EDGES_MS[i] if i < len(WAIT_EDGES_MS) else w[2], w[2])
            return w[2]

        with self._cv:
            waits = {k: (v[0], v[1], v[2], list(v[3])) for k, v in self.waits.items()}
        return {k: {"ticks": w[0], "p50_ms": round(quantile(w, 0.5), 3), "p99_ms": round(quantile(w, 0.99), 3),
                    "max_ms": round(w[2], 3), "total_s": round(w[1] / 1e3, 3)}
                for k, w in waits.items()}

    def _skipped(self, tick: int, needed: list[str], latched: list[str]) -> bool:
        """Only inputs the sim consumed at an earlier tick are missing (cmd_vel of k-1), the rest of
        `tick` held for SKIPPED_AFTER_S: the sim is past that tick, so it had that input or its
        watchdog braked without it, and a controller restarted meanwhile never sends it; waiting
        for the sim to be overtaken would cost its 10 s timeout at every tick (call with the lock)."""
        missing = [n for n in needed if (n, tick) not in self._held]
        if not missing or any(n not in self._skippable for n in missing) or \
                any(n not in self._latched for n in latched):
            return False
        now = time.monotonic()
        if self._rest_since[0] != tick:
            self._rest_since = (tick, now)
        return now - self._rest_since[1] >= SKIPPED_AFTER_S

    def take_latest(self, timeout_s: float) -> tuple[int, dict] | None:
        """Realtime: the newest of every input held, once every unlagged input has come at least
        once (a lagged one the shell does without, as after a lockstep restart), at the newest
        clock tick this process runs at, once. A process with an input taken at another's stamp
        (the mapper's estimate at its scan's) handles each of those others (its scans) once, at its
        stamp instead: it waits for that input at the stamp up to MATCH_WAIT_S, then takes the
        nearest held within MATCH_MAX_OFF_TICKS (counted as a drop); with none, the scan is
        dropped and counted, and the next is waited for."""
        needed = [i for i in self.inputs if i.lag == 0 or i.latched]

        def ready() -> bool:
            if not all(i.topic in (self._latched if i.latched else self._latest) for i in needed):
                return False
            if self._anchored:
                return all(self._latest[a][0] > k for a, k in self._anchored.items())
            return self._due > self.last_handled

        end = time.monotonic() + timeout_s
        with self._cv:
            while True:
                if not self._cv.wait_for(ready, max(0.0, end - time.monotonic())):
                    return None
                wait_s = self._match_wait()
                if wait_s > 0.0:
                    if time.monotonic() >= end:
                        return None
                    self._cv.wait(min(wait_s, end - time.monotonic()))
                    continue
                matched = {i.topic: self._at_stamp(i) for i in self._matched}
                for a in self._anchored:
                    self._anchored[a] = self._latest[a][0]
                if all(m is not None for m in matched.values()):
                    break
            tick = max(self._anchored.values()) if self._anchored else self._due
            out = {n: m for n, (_, m) in self._latest.items()}
            out.update(self._latched)
            out.update(matched)
            self.last_handled = tick
            return tick, out

    def _match_wait(self) -> float:
        """Realtime: seconds still to wait for an input at its anchor's stamp; 0 once every one is
        held there, or newer than it (the one of that stamp lost), or waited for long enough (call
        with the lock)."""
        pending = [i for i in self._matched
                   if self._latest[i.topic][0] < self._latest[i.at_stamp_of][0]]
        if not pending:
            return 0.0
        anchor = max(self._latest[i.at_stamp_of][0] for i in pending)
        now = time.monotonic()
        if self._match_since[0] != anchor:
            self._match_since = (anchor, now)
        return max(0.0, MATCH_WAIT_S - (now - self._match_since[1]))

    def _at_stamp(self, spec: Input):
        """The message of `spec`'s topic at its anchor's stamp, else the nearest held within
        MATCH_MAX_OFF_TICKS (counted as a drop: the pose it gives is another tick's), else None,
        the anchor's message dropped and counted (call with the lock)."""
        history, at = self._history[spec.topic], self._latest[spec.at_stamp_of][0]
        if at in history:
            return history[at]
        nearest = min(history, key=lambda k: (abs(k - at), -k))
        if abs(nearest - at) <= MATCH_MAX_OFF_TICKS:
            self.drops.drop(spec.topic, f"none at the stamp of {spec.at_stamp_of} (tick {at}): took tick {nearest}")
            return history[nearest]
        self.drops.drop(spec.at_stamp_of, f"tick {at} left out: no {spec.topic} within "
                        f"{MATCH_MAX_OFF_TICKS} tick of it (the nearest: {nearest})")
        return None

    def take_resend_request(self) -> bool:
        with self._cv:
            resend, self._resend = self._resend, False
            return resend
