"""Heap upkeep of the console process (app/upper/heap.py): a full collection after connections left,
then malloc_trim; the startup objects frozen out of the collector's way while it runs."""

from __future__ import annotations

import gc
import math
import weakref

import pytest

from app.upper import heap
from app.upper.heap import HeapKeeper


class Cycle:
    """An object in a reference cycle with itself: only the cyclic collector frees it."""

    def __init__(self) -> None:
        self.me = self


@pytest.fixture
def no_auto_gc():
    """The automatic collector off, so only the keeper can free a cycle here."""
    was = gc.isenabled()
    gc.disable()
    yield
    if was:
        gc.enable()


@pytest.fixture
def trims(monkeypatch):
    calls = []
    monkeypatch.setattr(heap, "trim_heap", lambda: calls.append(1) or True)
    return calls


@pytest.mark.parametrize("period", [0.0, -1.0, math.nan, math.inf, "30"])
def test_bad_period_is_refused(period):
    with pytest.raises(ValueError):
        HeapKeeper(period)


def test_upkeep_runs_once_per_period_and_never_bursts_after_a_gap(trims):
    keeper = HeapKeeper(30.0)
    assert not keeper.maintain(100.0)  # the first call only arms the clock
    assert not keeper.maintain(129.9)
    assert keeper.maintain(130.0) and len(trims) == 1
    assert not keeper.maintain(159.0)
    assert keeper.maintain(500.0)  # late by minutes: one upkeep, not twelve
    assert not keeper.maintain(500.1) and not keeper.maintain(529.9)
    assert keeper.maintain(530.0) and keeper.trims == len(trims) == 3


def test_a_departed_connection_makes_the_next_upkeep_collect_its_cycles(no_auto_gc, trims):
    keeper = HeapKeeper(1.0)
    keeper.maintain(0.0)
    left = Cycle()
    ref = weakref.ref(left)
    del left
    assert ref() is not None  # reference counting alone never frees a cycle
    assert keeper.maintain(1.0) and keeper.collections == 0  # nobody left: trim only
    assert ref() is not None
    keeper.note_disconnect(object())  # usable directly as a disconnect callback
    assert not keeper.maintain(1.5) and ref() is not None  # waits for its period
    assert keeper.maintain(2.0)
    assert ref() is None and keeper.collections == 1 and keeper.collected >= 1
    assert len(trims) == 2


def test_freeze_is_counted_and_the_last_stop_unfreezes():
    assert gc.get_freeze_count() == 0
    a, b = HeapKeeper(), HeapKeeper()
    try:
        a.start()
        frozen = gc.get_freeze_count()
        assert frozen > 0
        a.start()  # idempotent per keeper
        b.start()  # the second user only counts
        a.stop()
        assert gc.get_freeze_count() >= frozen  # b still runs
    finally:
        a.stop()
        b.stop()
    assert gc.get_freeze_count() == 0


def test_frozen_objects_are_skipped_by_a_full_collection(no_auto_gc):
    gc.collect()
    tracked = len(gc.get_objects())  # what a full collection traverses
    keeper = HeapKeeper()
    try:
        keeper.start()
        frozen = gc.get_freeze_count()
        left = len(gc.get_objects())
        assert left < 0.1 * tracked  # a full collection now walks a tenth or less
        assert abs(left + frozen - tracked) < 0.05 * tracked  # moved, not lost
    finally:
        keeper.stop()
    assert gc.get_freeze_count() == 0 and len(gc.get_objects()) >= frozen


def test_without_malloc_trim_the_keeper_still_collects(monkeypatch, no_auto_gc):
    monkeypatch.setattr(heap, "_libc", None)
    assert heap.trim_heap() is False  # a C library without malloc_trim: a no-op
    keeper = HeapKeeper(1.0)
    keeper.maintain(0.0)
    ref = weakref.ref(Cycle())
    keeper.note_disconnect()
    assert keeper.maintain(1.0) and ref() is None and keeper.trims == 1
