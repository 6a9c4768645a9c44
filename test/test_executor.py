"""
The node's executor (node.SetpointExecutor) runs callbacks as rclpy's SingleThreadedExecutor.

Plain subscription callbacks run in place (no Task), everything else through rclpy's Task
path: same messages, same order, same callback-group bookkeeping, an exception in a callback
ends spin_once as it does there.  Every node test spins through it too (ros_helpers.Spinner).
"""
from __future__ import annotations

import threading
import time

import pytest
from rcl_interfaces.msg import ParameterValue
from rcl_interfaces.srv import GetParameters
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future
import ros_helpers as rh
from ros_helpers import TIMEOUT
from rrrp_dynamics import executor as executor_module
from rrrp_dynamics.executor import fast_path_problems, make_executor, SetpointExecutor
from std_msgs.msg import Int64

DOMAIN_ID = rh.module_domain(54)
COUNT = 200


@pytest.fixture(scope='module')
def ctx():
    with rh.ros_context(DOMAIN_ID) as context:
        yield context


def _deliver(ctx, executor, make_callbacks):
    """Publish 0..COUNT-1 on a topic with two subscriptions; spin until both have all."""
    node = rclpy.create_node('executor_test', context=ctx)
    try:
        got = {'plain': [], 'coroutine': []}
        qos = QoSProfile(depth=COUNT)
        plain, coroutine = make_callbacks(got)
        group = MutuallyExclusiveCallbackGroup()
        node.create_subscription(Int64, 'numbers', plain, qos, callback_group=group)
        node.create_subscription(Int64, 'numbers', coroutine, qos, callback_group=group)
        ticks = []
        node.create_timer(0.01, lambda: ticks.append(1))
        pub = node.create_publisher(Int64, 'numbers', qos)
        executor.add_node(node)
        rh.wait_until(lambda: pub.get_subscription_count() == 2, 'both subscriptions matched',
                      TIMEOUT)
        for k in range(COUNT):
            pub.publish(Int64(data=k))
        for _ in range(100 * COUNT):
            if all(len(v) == COUNT for v in got.values()) and ticks:
                break
            executor.spin_once(timeout_sec=1.0)
        return got, bool(ticks)
    finally:
        executor.shutdown()
        node.destroy_node()


def _recording_callbacks(got):
    def plain(msg):
        got['plain'].append(msg.data)

    async def coroutine(msg):
        got['coroutine'].append(msg.data)
    return plain, coroutine


@pytest.mark.parametrize('executor_type', [SingleThreadedExecutor, SetpointExecutor])
def test_every_message_in_order_and_timers_as_rclpy(ctx, executor_type):
    got, ticked = _deliver(ctx, executor_type(context=ctx), _recording_callbacks)
    assert got == {'plain': list(range(COUNT)), 'coroutine': list(range(COUNT))}
    assert ticked


def test_a_plain_callback_runs_without_a_task_a_coroutine_in_one(ctx):
    executor = SetpointExecutor(context=ctx)
    running = {'plain': [], 'coroutine': []}

    def running_tasks():       # the executor's Tasks not done yet, i.e. the one running
        return sum(not task.done() for task, _, _ in executor._tasks)

    def make(got):
        def plain(msg):
            running['plain'].append(running_tasks())
            got['plain'].append(msg.data)

        async def coroutine(msg):
            running['coroutine'].append(running_tasks())
            got['coroutine'].append(msg.data)
        return plain, coroutine

    got, _ = _deliver(ctx, executor, make)
    assert got['plain'] == list(range(COUNT))
    assert running == {'plain': [0] * COUNT, 'coroutine': [1] * COUNT}


class _Boom(Exception):
    pass


@pytest.mark.parametrize('executor_type', [SingleThreadedExecutor, SetpointExecutor])
def test_an_exception_in_a_callback_ends_spin_once(ctx, executor_type):
    node = rclpy.create_node('executor_raise_test', context=ctx)
    executor = executor_type(context=ctx)
    try:
        calls = []

        def boom(msg):
            calls.append(msg.data)
            raise _Boom(msg.data)
        node.create_subscription(Int64, 'boom', boom, 10)
        pub = node.create_publisher(Int64, 'boom', 10)
        executor.add_node(node)
        rh.wait_until(lambda: pub.get_subscription_count() == 1, 'the subscription matched',
                      TIMEOUT)
        pub.publish(Int64(data=1))
        pub.publish(Int64(data=2))
        with pytest.raises(_Boom):
            for _ in range(100):
                executor.spin_once(timeout_sec=1.0)
        assert calls == [1]
        with pytest.raises(_Boom):       # the subscription is waited on again
            for _ in range(100):
                executor.spin_once(timeout_sec=1.0)
        assert calls == [1, 2]
    finally:
        executor.shutdown()
        node.destroy_node()


# ----- the wait set kept between waits: what changes it, and every kind of entity ------------
def _spin_in_thread(executor):
    errors = []

    def run():
        try:
            executor.spin()
        except ExternalShutdownException:
            errors.append('external shutdown')
        except BaseException as err:   # noqa: BLE001 — reported by the test
            errors.append(err)
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread, errors


def _stop(executor, thread, errors):
    executor.shutdown(timeout_sec=10.0)
    thread.join(timeout=10.0)
    assert not thread.is_alive(), 'spin() did not end after shutdown()'
    assert errors == []


@pytest.mark.parametrize('executor_type', [SingleThreadedExecutor, SetpointExecutor])
def test_entities_made_and_destroyed_while_spinning(ctx, executor_type):
    """A subscription and a timer made after spin() began are served; destroyed ones not."""
    node = rclpy.create_node('executor_change_test', context=ctx)
    executor = executor_type(context=ctx)
    executor.add_node(node)
    thread, errors = _spin_in_thread(executor)
    try:
        pub = node.create_publisher(Int64, 'late', 10)
        got, ticks = [], []
        sub = node.create_subscription(Int64, 'late', lambda m: got.append(m.data), 10)
        timer = node.create_timer(0.005, lambda: ticks.append(1))
        rh.wait_until(lambda: pub.get_subscription_count() == 1, 'late subscription', TIMEOUT)
        for k in range(5):
            pub.publish(Int64(data=k))
        rh.wait_until(lambda: got == [0, 1, 2, 3, 4] and len(ticks) >= 3,
                      'messages and ticks of entities made while spinning', TIMEOUT)
        node.destroy_subscription(sub)
        node.destroy_timer(timer)
        rh.wait_until(lambda: pub.get_subscription_count() == 0, 'subscription gone', TIMEOUT)
        settled = len(ticks)
        pub.publish(Int64(data=99))
        second = node.create_subscription(Int64, 'late', lambda m: got.append(-m.data), 10)
        rh.wait_until(lambda: pub.get_subscription_count() == 1, 'second subscription',
                      TIMEOUT)
        pub.publish(Int64(data=7))
        rh.wait_until(lambda: got[-1:] == [-7], 'the second subscription', TIMEOUT)
        assert got == [0, 1, 2, 3, 4, -7]
        assert len(ticks) <= settled + 1     # one tick may have been taken before destroy
        node.destroy_subscription(second)
    finally:
        _stop(executor, thread, errors)
        node.destroy_node()


def test_entities_made_from_another_thread_are_always_waited_on(ctx):
    """Subscriptions made one after another while it spins: each gets its message."""
    node = rclpy.create_node('executor_race_test', context=ctx)
    executor = SetpointExecutor(context=ctx)
    executor.add_node(node)
    thread, errors = _spin_in_thread(executor)
    try:
        got = []
        for k in range(40):
            pub = node.create_publisher(Int64, f'race{k}', 10)
            node.create_subscription(Int64, f'race{k}', lambda m: got.append(m.data), 10)
            rh.wait_until(lambda: pub.get_subscription_count() == 1, f'race{k} matched',
                          TIMEOUT)
            pub.publish(Int64(data=k))
            rh.wait_until(lambda: got[-1:] == [k], f'the message of subscription {k}',
                          TIMEOUT)
        assert got == list(range(40))
    finally:
        _stop(executor, thread, errors)
        node.destroy_node()


@pytest.mark.parametrize('executor_type', [SingleThreadedExecutor, SetpointExecutor])
def test_services_clients_and_guard_conditions(ctx, executor_type):
    """A service call, its response (a coroutine awaiting it) and a guard condition's callback."""
    server = rclpy.create_node('executor_server_test', context=ctx)
    client_node = rclpy.create_node('executor_client_test', context=ctx)
    executor = executor_type(context=ctx)
    for node in (server, client_node):
        executor.add_node(node)
    thread, errors = _spin_in_thread(executor)
    try:
        def echo(request, response):
            response.values = [ParameterValue(type=4, string_value=f'{n} seen')
                               for n in request.names]
            return response
        server.create_service(GetParameters, 'echo', echo)
        client = client_node.create_client(GetParameters, 'echo')
        assert client.wait_for_service(timeout_sec=TIMEOUT)
        answers = []

        async def ask():
            response = await client.call_async(GetParameters.Request(names=['x']))
            answers.append(response.values[0].string_value)
        executor.create_task(ask)
        rh.wait_until(lambda: answers == ['x seen'], 'the service answered', TIMEOUT)

        fired = []
        guard = server.create_guard_condition(lambda: fired.append(1))
        guard.trigger()
        rh.wait_until(lambda: fired == [1], 'the guard condition callback', TIMEOUT)
        guard.trigger()
        rh.wait_until(lambda: fired == [1, 1], 'the guard condition again', TIMEOUT)
    finally:
        _stop(executor, thread, errors)
        server.destroy_node()
        client_node.destroy_node()


def test_spin_until_future_complete_and_timeouts(ctx):
    node = rclpy.create_node('executor_timeout_test', context=ctx)
    executor = SetpointExecutor(context=ctx)
    try:
        executor.add_node(node)
        start = time.monotonic()
        executor.spin_once(timeout_sec=0.2)           # nothing to do: waits the whole timeout
        waited = time.monotonic() - start
        assert 0.19 <= waited < TIMEOUT
        start = time.monotonic()
        executor.spin_once(timeout_sec=0)
        assert time.monotonic() - start < 5.0
        future = Future()
        node.create_timer(0.01, lambda: future.set_result('done'))
        executor.spin_until_future_complete(future, timeout_sec=TIMEOUT)
        assert future.result() == 'done'
    finally:
        executor.shutdown()
        node.destroy_node()


def test_an_incompatible_qos_event_reaches_its_callback(ctx):
    """A QoS event handler (a waitable) is waited on and run like rclpy's executor does."""
    node = rclpy.create_node('executor_event_test', context=ctx)
    executor = SetpointExecutor(context=ctx)
    events = []
    try:
        callbacks = SubscriptionEventCallbacks(incompatible_qos=lambda e: events.append(e))
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(Int64, 'qos_event', lambda m: None, reliable,
                                 event_callbacks=callbacks)
        node.create_publisher(Int64, 'qos_event',
                              QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        executor.add_node(node)
        deadline = time.monotonic() + TIMEOUT
        while not events and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.5)
        assert events and events[0].total_count >= 1
    finally:
        executor.shutdown()
        node.destroy_node()


def test_a_context_shut_down_ends_spin_with_external_shutdown():
    with rh.ros_context(DOMAIN_ID) as context:
        node = rclpy.create_node('executor_context_test', context=context)
        executor = SetpointExecutor(context=context)
        executor.add_node(node)
        thread, errors = _spin_in_thread(executor)
        time.sleep(0.2)        # let spin() reach its wait (the test passes without it too)
        context.try_shutdown()
        thread.join(timeout=TIMEOUT)
        assert not thread.is_alive()
        assert errors == ['external shutdown']
        executor.shutdown()
        node.destroy_node()


# ----- the start-up check: the fast path only on the rclpy it was written for -----------------
def _made(ctx, monkeypatch, variable=None):
    """Return (the executor make_executor makes, its warnings)."""
    if variable is None:
        monkeypatch.delenv('RRRP_EXECUTOR', raising=False)
    else:
        monkeypatch.setenv('RRRP_EXECUTOR', variable)
    warnings = []
    executor = make_executor(context=ctx, warn=warnings.append)
    executor.shutdown()
    return executor, warnings


def test_this_rclpy_gets_the_fast_path(ctx, monkeypatch):
    assert fast_path_problems() == []
    executor, warnings = _made(ctx, monkeypatch)
    assert type(executor) is SetpointExecutor and warnings == []
    executor, warnings = _made(ctx, monkeypatch, 'setpoint')
    assert type(executor) is SetpointExecutor and warnings == []


def test_rrrp_executor_rclpy_forces_rclpys_executor(ctx, monkeypatch):
    executor, warnings = _made(ctx, monkeypatch, 'rclpy')
    assert type(executor) is SingleThreadedExecutor
    assert len(warnings) == 1 and warnings[0].endswith(': RRRP_EXECUTOR=rclpy')


def test_an_unknown_rrrp_executor_is_named_and_falls_back(ctx, monkeypatch):
    executor, warnings = _made(ctx, monkeypatch, 'fast')
    assert type(executor) is SingleThreadedExecutor
    assert len(warnings) == 1 and "RRRP_EXECUTOR='fast'" in warnings[0]


@pytest.mark.parametrize('version, named', [('8.0.0', 'rclpy 8.0.0, not 7.x'),
                                            (None, 'rclpy of unknown version, not 7.x')])
def test_another_rclpy_version_falls_back(ctx, monkeypatch, version, named):
    monkeypatch.setattr(executor_module, 'rclpy_version', lambda: version)
    executor, warnings = _made(ctx, monkeypatch)
    assert type(executor) is SingleThreadedExecutor
    assert len(warnings) == 1 and named in warnings[0]


@pytest.mark.parametrize('owner, member', [(Executor, '_take_guard_condition'),
                                           (Executor, '_make_handler'),
                                           (SingleThreadedExecutor, '_spin_once_impl')])
def test_a_missing_executor_method_falls_back_naming_it(ctx, monkeypatch, owner, member):
    monkeypatch.delattr(owner, member)
    executor, warnings = _made(ctx, monkeypatch)
    assert type(executor) is SingleThreadedExecutor
    assert len(warnings) == 1 and f'no SingleThreadedExecutor.{member}' in warnings[0]


def test_missing_rcl_internals_fall_back_naming_them(ctx, monkeypatch):
    monkeypatch.setattr(executor_module, 'TimeoutObject', None)
    monkeypatch.delattr(executor_module._rclpy.WaitSet, 'clear_entities')
    executor, warnings = _made(ctx, monkeypatch)
    assert type(executor) is SingleThreadedExecutor
    assert len(warnings) == 1
    assert 'no rclpy.executors.TimeoutObject' in warnings[0]
    assert 'no WaitSet.clear_entities' in warnings[0]


def test_a_missing_attribute_of_a_made_executor_falls_back(ctx, monkeypatch):
    init = SetpointExecutor.__init__

    def without_tracker(self, **kwargs):
        init(self, **kwargs)
        del self._work_tracker
    monkeypatch.setattr(SetpointExecutor, '__init__', without_tracker)
    executor, warnings = _made(ctx, monkeypatch)
    assert type(executor) is SingleThreadedExecutor
    assert len(warnings) == 1 and 'no executor attribute _work_tracker' in warnings[0]
