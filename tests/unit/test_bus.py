"""The in-process bus: latest value per topic, subscribers, unsubscribe."""

from __future__ import annotations

from autopilot.core.bus import Bus


def test_latest_is_the_last_published_and_default_otherwise():
    bus = Bus()
    assert bus.latest("imu") is None
    assert bus.latest("imu", "nothing") == "nothing"
    bus.publish("imu", 1)
    bus.publish("imu", 2)
    assert bus.latest("imu") == 2
    assert bus.latest("imu", "nothing") == 2


def test_a_published_none_is_a_value():
    bus = Bus()
    bus.publish("status", None)
    assert bus.latest("status", "default") is None
    assert bus.topics() == ["status"]


def test_subscribers_hear_every_message_of_their_topic_only_in_order():
    bus = Bus()
    a, b, other = [], [], []
    bus.subscribe("att", a.append)
    bus.subscribe("att", b.append)
    bus.subscribe("pos", other.append)
    for i in range(3):
        bus.publish("att", i)
    assert a == b == [0, 1, 2]
    assert other == []


def test_subscriber_sees_latest_already_updated():
    bus = Bus()
    seen = []
    bus.subscribe("t", lambda m: seen.append(bus.latest("t")))
    bus.publish("t", "x")
    assert seen == ["x"]


def test_subscribing_does_not_replay_the_past():
    bus = Bus()
    bus.publish("t", "old")
    got = []
    bus.subscribe("t", got.append)
    assert got == []
    bus.publish("t", "new")
    assert got == ["new"]


def test_unsubscribe_stops_one_subscriber_and_keeps_the_others():
    bus = Bus()
    a, b = [], []
    stop_a = bus.subscribe("t", a.append)
    bus.subscribe("t", b.append)
    bus.publish("t", 1)
    stop_a()
    bus.publish("t", 2)
    assert a == [1]
    assert b == [1, 2]


def test_the_same_callback_twice_is_called_twice_and_unsubscribed_once_each():
    bus = Bus()
    got = []
    first = bus.subscribe("t", got.append)
    bus.subscribe("t", got.append)
    bus.publish("t", 1)
    first()
    bus.publish("t", 2)
    assert got == [1, 1, 2]


def test_a_subscriber_that_unsubscribes_itself_does_not_rob_the_next_one():
    bus = Bus()
    got = []
    stop = None

    def once(message):
        got.append(("once", message))
        stop()

    stop = bus.subscribe("t", once)
    bus.subscribe("t", lambda m: got.append(("always", m)))
    bus.publish("t", 1)
    bus.publish("t", 2)
    assert got == [("once", 1), ("always", 1), ("always", 2)]


def test_topics_lists_published_topics_sorted():
    bus = Bus()
    bus.subscribe("never_published", lambda m: None)
    for t in ("vehicle_status", "actuator_motors", "sensor_imu"):
        bus.publish(t, 0)
    assert bus.topics() == ["actuator_motors", "sensor_imu", "vehicle_status"]
