"""
The node's executor: rclpy's SingleThreadedExecutor with one wait set kept between waits.

rclpy's executor rebuilds its wait set in Python for every wait: it gathers every entity of
every node, filters them, enters each handle, sums NumberOfEntities, creates a new rcl wait
set, adds every entity and then looks every entity up in the ready lists, in a generator
(doc/performance.md: more of the node's CPU a setpoint than the core).
SetpointExecutor gathers the entities once, when they change (``wake``, ``add_node``,
``remove_node``: rclpy's nodes call ``wake`` whenever they create or destroy one), keeps
one rcl wait set of their size and, for each wait, only clears and refills it.  Ready
entities are executed one per ``spin_once``, in rclpy's order (waitables, then per node
timers, subscriptions, guard conditions, clients, services).  A plain (non-coroutine)
subscription callback runs in place; everything else through rclpy's own handler (a Task,
``Executor._make_handler``).  ``spin_until_future_complete``, and any call while a Task is
pending (a coroutine callback waiting on a future), go to rclpy's own path.

Below rclpy's public API, in this module only: the rcl wait set
(``rclpy.impl.implementation_singleton.rclpy_implementation.WaitSet``, as
``rclpy.wait_for_message`` and ``Waitable.add_to_wait_set`` use it) and the executor's
protected members a custom executor shares with rclpy's (``_make_handler``, ``_take_*``,
``_tasks``, ``_guard``, ``_sigint_gc``, ``_work_tracker``, ``_is_shutdown``).  Checked
against rclpy 7.1 (Jazzy) by test/test_executor.py.  ``make_executor`` checks all of it at
start-up (rclpy's major version, every member, a trial wait set) and falls back to rclpy's
public SingleThreadedExecutor with one warning naming what is missing, as it does with
``RRRP_EXECUTOR=rclpy`` in the environment: a newer rclpy may cost speed, never the node.
"""
from __future__ import annotations

from collections import deque
from importlib import metadata
import inspect
import os
import time

from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

# Below the public API: each may be missing in another rclpy (make_executor then falls back).
try:
    from rclpy.executors import TimeoutObject
except ImportError:
    TimeoutObject = None
try:
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
except ImportError:
    _rclpy = None
try:
    from rclpy.utilities import timeout_sec_to_nsec
except ImportError:
    timeout_sec_to_nsec = None

#: The environment variable that forces rclpy's own executor: RRRP_EXECUTOR=rclpy.
EXECUTOR_VARIABLE = 'RRRP_EXECUTOR'
#: The rclpy major version the fast path was written against (Jazzy: rclpy 7.x).
RCLPY_MAJOR = 7

# The kinds of ready work (the order they run in is _Entities.lookup's).
_WAITABLE, _TIMER, _PLAIN_SUBSCRIPTION, _SUBSCRIPTION, _GUARD, _CLIENT, _SERVICE = range(7)
#: The Executor method that takes an entity of each kind from its wait list (rclpy's).
_TAKE = {_WAITABLE: '_take_waitable', _TIMER: '_take_timer',
         _SUBSCRIPTION: '_take_subscription', _GUARD: '_take_guard_condition',
         _CLIENT: '_take_client', _SERVICE: '_take_service'}


class _Entities:
    """The entities of an executor's nodes, their handles and the wait set they fit in."""

    def __init__(self, executor, changes):
        self.changes = changes        # the executor's count of changes when gathered
        context = executor.context
        nodes = executor.get_nodes()
        self.waitables = [(w, node) for node in nodes for w in node.waitables]
        # (kind, ready-list name, entity, node, handle pointer), in the order rclpy runs one
        # wait's ready entities: node by node, timers, subscriptions, guard conditions,
        # clients, services (the waitables before all of them).
        self.lookup = []
        for node in nodes:
            for kind, name, group in ((_TIMER, 'timer', node.timers),
                                      (_SUBSCRIPTION, 'subscription', node.subscriptions),
                                      (_GUARD, 'guard_condition', node.guards),
                                      (_CLIENT, 'client', node.clients),
                                      (_SERVICE, 'service', node.services)):
                for entity in group:
                    what = (_PLAIN_SUBSCRIPTION
                            if kind == _SUBSCRIPTION and _plain(entity.callback) else kind)
                    self.lookup.append((what, name, entity, node, entity.handle.pointer))
        self.kinds = sorted({name for _, name, _, _, _ in self.lookup})
        self.node_guards = [entity for kind, _, entity, _, _ in self.lookup if kind == _GUARD]
        handles = [(name, entity.handle) for _, name, entity, _, _ in self.lookup]
        handles += [('guard_condition', executor._guard.handle),
                    ('guard_condition', executor._sigint_gc.handle)]
        # What each wait enters (marks in use, so that no other thread destroys it during
        # the wait) and leaves: every handle, the waitables, the context.
        self.in_use = [h for _, h in handles] + [w for w, _ in self.waitables] + [context.handle]

        counts = dict.fromkeys(_WAIT_SET_SIZES, 0)
        for name, _ in handles:
            counts[name] += 1
        for waitable, _ in self.waitables:
            n = waitable.get_num_entities()
            for name, attribute in _WAIT_SET_SIZES.items():
                counts[name] += getattr(n, attribute)
        with context.handle:
            self.wait_set = _rclpy.WaitSet(*counts.values(), context.handle)
        self.adders = [(getattr(self.wait_set, f'add_{name}'), handle)
                       for name, handle in handles]


#: The rcl wait set's sizes, in the order of its constructor: entity kind → NumberOfEntities.
_WAIT_SET_SIZES = {'subscription': 'num_subscriptions',
                   'guard_condition': 'num_guard_conditions', 'timer': 'num_timers',
                   'client': 'num_clients', 'service': 'num_services', 'event': 'num_events'}


def _never() -> bool:
    return False


def _plain(callback) -> bool:
    return not inspect.iscoroutinefunction(callback)


class SetpointExecutor(SingleThreadedExecutor):
    """A SingleThreadedExecutor that keeps its wait set and runs plain callbacks in place."""

    def __init__(self, *, context=None):
        # Entities are gathered again before a wait when their count of changes is not the
        # executor's: wake() (from any thread) counts one before it wakes the wait.
        self._changes = 0
        self._entities = None
        self._ready = deque()         # (kind, entity, node) ready in the last wait, not yet run
        super().__init__(context=context)

    # ----- what makes the entities be gathered again -------------------------------------
    def wake(self) -> None:
        self._changes += 1
        super().wake()

    def add_node(self, node) -> bool:
        self._changes += 1
        return super().add_node(node)

    def remove_node(self, node) -> None:
        self._changes += 1
        super().remove_node(node)

    # ----- spinning ----------------------------------------------------------------------
    def _spin_once_impl(self, timeout_sec=None, wait_condition=None):
        if wait_condition is not None or isinstance(timeout_sec, TimeoutObject) or self._tasks:
            # rclpy's own path: spin_until_future_complete, or a Task to resume.
            self._ready.clear()
            # One condition object for every call: rclpy goes on with its generator of ready
            # work only while it is called with the same arguments.
            super()._spin_once_impl(timeout_sec, wait_condition or _never)
            return
        self._cb_iter = None          # what rclpy's path left is seen again by the next wait
        if not self._ready:
            self._wait_for_work(timeout_sec_to_nsec(timeout_sec))
        if self._ready and not self._is_shutdown:
            self._execute(*self._ready.popleft())

    def _wait_for_work(self, timeout_nsec):
        """Wait until some entity is ready or the timeout (ns; < 0: none) has passed."""
        deadline = None if timeout_nsec < 0 else time.monotonic_ns() + timeout_nsec
        while not (self._ready or self._tasks or self._is_shutdown):   # a Task: rclpy's path
            left = -1 if deadline is None else max(0, deadline - time.monotonic_ns())
            self._wait(left)
            if not self._context.ok():
                raise ExternalShutdownException()
            if deadline is not None and time.monotonic_ns() >= deadline:
                return

    def _wait(self, timeout_nsec):
        entered, in_use = 0, ()
        if self._is_shutdown:
            return
        try:
            entities, changes = self._entities, self._changes
            if entities is None or entities.changes != changes:
                # Counted before gathering: a change while gathering gathers again next wait.
                entities = self._entities = _Entities(self, changes)
            for gc in entities.node_guards:      # triggered before, not run yet: again
                if gc._executor_triggered:
                    gc.trigger()
            in_use = entities.in_use
            for item in in_use:
                item.__enter__()
                entered += 1
            wait_set = entities.wait_set
            wait_set.clear_entities()
            for add, handle in entities.adders:
                add(handle)
            for waitable, _ in entities.waitables:
                waitable.add_to_wait_set(wait_set)
            wait_set.wait(timeout_nsec)
            if self._is_shutdown or not self._context.ok():
                return
            self._collect_ready(entities, wait_set)
        except InvalidHandle:      # destroyed by another thread since gathered: again
            self._entities = None
        finally:
            for item in in_use[:entered]:
                item.__exit__(None, None, None)

    def _collect_ready(self, entities, wait_set):
        """Queue the ready entities of the last wait, in rclpy's order."""
        ready = self._ready
        for waitable, node in entities.waitables:
            if waitable.is_ready(wait_set):
                ready.append((_WAITABLE, waitable, node))
        pointers = {name: wait_set.get_ready_entities(name) for name in entities.kinds}
        for kind, name, entity, node, pointer in entities.lookup:
            if pointer in pointers[name]:
                if kind == _GUARD:
                    entity._executor_triggered = True    # the wait took its trigger
                ready.append((kind, entity, node))

    def _execute(self, kind, entity, node):
        if kind == _PLAIN_SUBSCRIPTION:
            self._run_plain_subscription(entity)
            return
        if kind == _TIMER and not _timer_ready(entity):
            return
        if kind == _GUARD and not entity._executor_triggered:
            return
        if not entity.callback_group.can_execute(entity):
            return
        handler = self._make_handler(entity, node, getattr(self, _TAKE[kind]))
        handler()
        if handler.done():
            with self._tasks_lock:
                self._tasks = [t for t in self._tasks if t[0] is not handler]
        if handler.exception() is not None:
            raise handler.exception()
        handler.result()

    def _run_plain_subscription(self, subscription):
        """Take one message and run a plain subscription callback to its end, in place."""
        group = subscription.callback_group
        if not group.beginning_execution(subscription):
            return
        try:
            with self._work_tracker:
                execute = self._take_subscription(subscription)
                if execute is not None:
                    # A plain callback runs to its end in the first step of rclpy's coroutine.
                    try:
                        execute().send(None)
                    except StopIteration:
                        pass
        finally:
            group.ending_execution(subscription)


def _timer_ready(timer) -> bool:
    try:
        with timer.handle:
            return timer.handle.is_timer_ready()
    except InvalidHandle:       # destroyed since the wait
        return False


# ----- the start-up check and the fallback ---------------------------------------------------
#: Methods of rclpy's SingleThreadedExecutor this module overrides or calls.
_EXECUTOR_METHODS = ('_spin_once_impl', '_make_handler', '_take_waitable', '_take_timer',
                     '_take_subscription', '_take_guard_condition', '_take_client',
                     '_take_service', 'wake', 'add_node', 'remove_node', 'get_nodes')
#: Attributes an rclpy executor has once made, that this module reads or writes.
_EXECUTOR_ATTRIBUTES = ('_tasks', '_tasks_lock', '_guard', '_sigint_gc', '_work_tracker',
                        '_is_shutdown', '_context', '_cb_iter')
#: Methods of the rcl wait set this module calls (beside add_<kind> of _WAIT_SET_SIZES).
_WAIT_SET_METHODS = ('clear_entities', 'wait', 'get_ready_entities')


def rclpy_version() -> str | None:
    """Return the installed rclpy's version (None: its package metadata is missing)."""
    try:
        return metadata.version('rclpy')
    except metadata.PackageNotFoundError:
        return None


def fast_path_problems() -> list[str]:
    """Say what of rclpy's internals SetpointExecutor needs is missing here ([]: none)."""
    problems = []
    version = rclpy_version()
    major = version.split('.')[0] if version else None
    if major != str(RCLPY_MAJOR):
        problems.append(f'rclpy {version or "of unknown version"}, not {RCLPY_MAJOR}.x '
                        '(Jazzy)')
    for name, value in (('rclpy.executors.TimeoutObject', TimeoutObject),
                        ('rclpy.utilities.timeout_sec_to_nsec', timeout_sec_to_nsec),
                        ('rclpy.impl.implementation_singleton.rclpy_implementation', _rclpy)):
        if value is None:
            problems.append(f'no {name}')
    problems += [f'no SingleThreadedExecutor.{name}' for name in _EXECUTOR_METHODS
                 if not callable(getattr(SingleThreadedExecutor, name, None))]
    wait_set = getattr(_rclpy, 'WaitSet', None)
    if _rclpy is not None and wait_set is None:
        problems.append('no rclpy_implementation.WaitSet')
    elif wait_set is not None:
        methods = _WAIT_SET_METHODS + tuple(f'add_{kind}' for kind in _WAIT_SET_SIZES
                                            if kind != 'event')
        problems += [f'no WaitSet.{name}' for name in methods if not hasattr(wait_set, name)]
    return problems


def _made_problems(executor) -> list[str]:
    """Check what only an executor once made has: its attributes, a wait set of its context."""
    problems = [f'no executor attribute {name}' for name in _EXECUTOR_ATTRIBUTES
                if not hasattr(executor, name)]
    if not problems:
        try:
            with executor._context.handle:
                _rclpy.WaitSet(*([0] * len(_WAIT_SET_SIZES)), executor._context.handle)
        except Exception as err:   # noqa: BLE001 — any failure means: not this rclpy's
            problems.append(f'WaitSet{(0,) * len(_WAIT_SET_SIZES)} failed: '
                            f'{type(err).__name__}: {err}')
    return problems


def make_executor(*, context=None, warn=None):
    """
    Make the node's executor: SetpointExecutor, or rclpy's SingleThreadedExecutor.

    rclpy's (public) executor when ``RRRP_EXECUTOR=rclpy`` is set or when anything the fast
    path relies on is missing (``fast_path_problems``), saying so and why in one ``warn``
    (default: a warning on rclpy's logger ``rrrp_dynamics.executor``).
    """
    choice = os.environ.get(EXECUTOR_VARIABLE, '')
    if choice == 'rclpy':
        problems = [f'{EXECUTOR_VARIABLE}=rclpy']
    else:
        problems = fast_path_problems()
        if choice not in ('', 'setpoint'):
            problems.insert(0, f"{EXECUTOR_VARIABLE}={choice!r} is neither 'setpoint' nor "
                               "'rclpy'")
    if not problems:
        executor = SetpointExecutor(context=context)
        problems = _made_problems(executor)
        if not problems:
            return executor
        executor.shutdown()
    if warn is None:
        from rclpy.logging import get_logger
        warn = get_logger('rrrp_dynamics.executor').warning
    warn("using rclpy's SingleThreadedExecutor, not the node's own (slower): "
         + '; '.join(problems))
    return SingleThreadedExecutor(context=context)
