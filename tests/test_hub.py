"""The hub: every subscriber its own bounded queue, drops counted, state conflated."""

import asyncio
import threading

from app import stream
from app.hub import Hub, Message

MEAS = stream.Meas(accel_m_s2=(0.0, 0.0, 9.81), gyro_rad_s=(0.0, 0.0, 0.0))


def sample(i, source="live"):
    return Message(stream.Sample(t_s=i / 100, source=source, phase=None, meas=MEAS, pred=None))


def status(n):
    return stream.Status(
        source="live",
        mode="live",
        link=None,
        gait=stream.GaitState(),
        control=stream.ControlState(holder=None),
        model=stream.ModelState(variant="paper", flags={}),
        recording=None,
        fidelity=None,
        clients=n,
        uptime_s=0.0,
    )


def ack(i):
    return stream.AckEvent(source="live", wall_s=1.0, command="GAIT", seq=i, t_effective_s=0.0)


def test_a_full_queue_drops_the_oldest_and_counts_it():
    hub = Hub()
    slow = hub.subscribe("slow", maxsize=10)
    for i in range(25):
        hub.publish(sample(i))
    got = slow.take()
    assert [m.value.t_s for m in got] == [i / 100 for i in range(15, 25)]
    assert slow.drops == 15


def test_a_stopped_subscriber_never_delays_the_others():
    async def scenario():
        hub = Hub()
        hub.subscribe("stopped", maxsize=5)  # never read
        fast = hub.subscribe("fast", maxsize=100)
        received = []

        async def reader():
            while len(received) < 1000:
                received.extend(await fast.get_batch())

        task = asyncio.create_task(reader())
        for i in range(1000):
            hub.publish(sample(i))
            if i % 50 == 0:
                await asyncio.sleep(0)
        await asyncio.wait_for(task, 5)
        stopped = next(s for s in hub.subscribers if s.name == "stopped")
        return received, fast.drops, stopped.drops

    received, fast_drops, stopped_drops = asyncio.run(scenario())
    assert len(received) == 1000 and fast_drops == 0
    assert stopped_drops == 995


def test_state_keeps_only_the_latest_and_new_subscribers_get_it():
    hub = Hub()
    early = hub.subscribe("early")
    for i in range(5):
        hub.publish(status(i))
    late = hub.subscribe("late")
    assert [m.value.clients for m in early.take()] == [4]
    assert [m.value.clients for m in late.take()] == [4]


def test_events_are_never_merged_and_come_first():
    hub = Hub()
    sub = hub.subscribe("s", maxsize=3)
    for i in range(5):
        hub.publish(sample(i))
        hub.publish(ack(i))
    got = sub.take()
    assert [m.value.seq for m in got[:5]] == [0, 1, 2, 3, 4]
    assert [m.type for m in got[5:]] == ["sample"] * 3


def test_each_message_is_encoded_once():
    hub = Hub()
    subs = [hub.subscribe(f"ws:{i}") for i in range(10)]
    msg = sample(1)
    hub.publish(msg)
    texts = {id(s.take()[0].text) for s in subs}
    assert len(texts) == 1 and msg.text.startswith('{"type":"sample","t_s":0.01,"source":"live"')


def test_type_filters():
    hub = Hub()
    only_fins = hub.subscribe("3d", types=("fins",))
    hub.publish(sample(1))
    hub.publish(stream.Fins(t_s=0.0, source="live", cycle=0, left_deg=[0, 0, 0], right_deg=[0, 0, 0]))
    assert [m.type for m in only_fins.take()] == ["fins"]


def test_a_wait_cancelled_as_a_message_arrives_ends_cancelled():
    """The recorder and the replay stop their loops by cancelling or closing; a cancel that
    lands in the same turn as a message (asyncio.wait_for on 3.11 loses it) must still end them."""

    async def scenario():
        hub = Hub()
        sub = hub.subscribe("s")
        task = asyncio.create_task(sub.wait(10.0))
        await asyncio.sleep(0)  # the task is waiting
        hub.publish(sample(0))  # wakes it ...
        task.cancel()  # ... and is cancelled in the same turn
        try:
            await task
        except asyncio.CancelledError:
            return "cancelled"
        return "kept running"

    assert asyncio.run(scenario()) == "cancelled"


def test_wait_returns_on_a_message_on_close_and_on_its_timeout():
    async def scenario():
        hub = Hub()
        sub = hub.subscribe("s")
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await sub.wait(0.05)  # nothing: the timeout
        timed_out = loop.time() - t0 >= 0.05
        loop.call_soon(hub.publish, sample(1))
        await sub.wait(10.0)
        got = sub.pending
        sub.take()
        loop.call_soon(sub.close)
        await sub.wait(10.0)
        return timed_out, got, sub.closed

    assert asyncio.run(scenario()) == (True, 1, True)


def test_publish_refuses_to_run_off_the_loops_thread():
    """The hub is the event loop's: another thread must hand its messages over."""
    hub = Hub()
    errors = []

    def other():
        try:
            hub.publish(sample(1))
        except RuntimeError as exc:
            errors.append(str(exc))

    t = threading.Thread(target=other)
    t.start()
    t.join()
    assert errors and "call_soon_threadsafe" in errors[0] and hub.published == 0
    hub.publish(sample(2))  # the thread that made it
    assert hub.published == 1


def test_every_route_runs_on_the_event_loop():
    """A plain ``def`` route would run in FastAPI's thread pool and change the twin off the loop
    (where Hub.publish refuses to run): every route of every router is a coroutine."""
    import inspect

    from fastapi.routing import APIRoute, APIWebSocketRoute

    from app.api import calibration, dashboard, lab, live, model, replay, robot, sessions

    routes = [
        r
        for m in (robot, model, sessions, calibration, lab, replay, live, dashboard)
        for r in m.router.routes
        if isinstance(r, APIRoute | APIWebSocketRoute)
    ]
    assert len(routes) > 40
    for r in routes:
        assert inspect.iscoroutinefunction(r.endpoint), f"{r.path} runs off the loop"
