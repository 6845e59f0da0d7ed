"""common/recording/compare.py, the comparison core of replay and diff: field walk, tolerance, hashes."""

from __future__ import annotations

from zenav.common.protocol import messages
from zenav.common.protocol.codec import encode
from zenav.common.recording.compare import compare_topic, field_diff, first_divergence, topic_hashes

ODOM = "nav_msgs/msg/Odometry"


def odom(x: float, cov0: float = 0.0):
    return messages.odometry(1_000_000, x, 2.0, 0.1, 0.5, 0.0, pose_cov=[cov0, 0, 0, 0, 0, 0])


def test_field_diff_names_the_nested_field_and_both_values():
    d = field_diff(odom(1.0), odom(1.25))
    assert d.path == "pose.pose.position.x" and (d.a, d.b) == (1.0, 1.25)


def test_field_diff_finds_the_first_differing_array_element():
    d = field_diff(odom(1.0, 0.0), odom(1.0, 0.5))
    assert d.path.startswith("pose.covariance[0]") and (d.a, d.b) == (0.0, 0.5)


def test_tolerance_accepts_small_float_changes_only():
    assert field_diff(odom(1.0), odom(1.0 + 1e-9), tol=1e-6) is None
    assert field_diff(odom(1.0), odom(1.0 + 1e-3), tol=1e-6) is not None
    assert field_diff(odom(1.0), odom(1.0 + 1e-9)) is not None  # exact by default


def test_event_json_is_walked_to_the_key():
    a = messages.event("arrived", 5, "controller", x=1.0)
    b = messages.event("arrived", 5, "controller", x=1.5)
    d = field_diff(a, b)
    assert d.path == "data.x" and (d.a, d.b) == (1.0, 1.5)


def test_compare_topic_counts_identical_missing_and_extra_and_keeps_the_first():
    raw = {k: [encode(odom(float(k)), ODOM)] for k in range(5)}
    changed = dict(raw)
    changed[3] = [encode(odom(99.0), ODOM)]
    del changed[1]
    changed[7] = [encode(odom(7.0), ODOM)]
    rep = compare_topic("odom", ODOM, raw, changed, last_tick=10)
    assert (rep.compared, rep.identical, rep.missing, rep.extra) == (4, 3, 1, 1)
    assert rep.first.tick == 1 and rep.first.line().endswith("missing in replayed")
    later = compare_topic("x", ODOM, {3: raw[3]}, {3: changed[3]})
    assert first_divergence([later, rep]).tick == 1
    assert "field pose.pose.position.x: recorded 3.0 vs replayed 99.0" in later.first.line()


def test_topic_hash_changes_with_a_byte_or_a_tick():
    raw = {k: [encode(odom(float(k)), ODOM)] for k in range(3)}
    assert topic_hashes(raw) == topic_hashes(dict(raw))
    assert topic_hashes(raw) != topic_hashes({**raw, 2: [encode(odom(2.5), ODOM)]})
    assert topic_hashes(raw) != topic_hashes({0: raw[0], 1: raw[1], 3: raw[2]})


def test_compare_topic_counts_what_only_the_tolerance_lets_through():
    a = {0: [encode(odom(1.0), ODOM)], 1: [encode(odom(2.0), ODOM)]}
    b = {0: [encode(odom(1.0 + 1e-9), ODOM)], 1: [encode(odom(2.0), ODOM)]}
    exact = compare_topic("odom", ODOM, a, b)
    loose = compare_topic("odom", ODOM, a, b, tol=1e-6)
    assert not exact.ok and exact.first.tick == 0
    assert loose.ok and (loose.identical, loose.within_tolerance) == (1, 1)
