"""A tick's Rerun logs are held while its messages go out, then done in the order they were made;
outside a hold every call goes straight through, and close() is never held."""

from __future__ import annotations

from zenav.common.recording.sinks import HeldRerun


class Calls:
    """A sink that writes down what it was asked to do."""

    stopped = None

    def __init__(self):
        self.done = []

    def scalars(self, entity, values):
        self.done.append(("scalars", entity, tuple(values)))

    def trail(self, source, x, y, radius=0.02):
        self.done.append(("trail", source, x, y, radius))

    def close(self):
        self.done.append(("close",))


def test_held_logs_wait_for_release_and_keep_their_order():
    sink = Calls()
    rerun = HeldRerun(sink)
    rerun.scalars("a", [1.0])
    assert sink.done == [("scalars", "a", (1.0,))]  # not held: at once
    rerun.hold()
    rerun.trail("drive", 1.0, 2.0, radius=0.05)
    rerun.scalars("b", [2.0])
    assert len(sink.done) == 1  # held until the tick's messages are out
    rerun.release()
    assert sink.done[1:] == [("trail", "drive", 1.0, 2.0, 0.05), ("scalars", "b", (2.0,))]
    rerun.release()  # nothing held: nothing done twice
    assert len(sink.done) == 3
    rerun.hold()
    rerun.close()
    assert sink.done[-1] == ("close",) and rerun.stopped is None
