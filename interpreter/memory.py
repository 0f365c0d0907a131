"""Working memory in the manner of NAOqi's ALMemory: a thread-safe key-value store that also
records *who* wrote each key and *when* (the provenance by which fitness is routed).

Public, string-keyed API (ALMemory names in brackets): :meth:`insert` (``insertData``),
:meth:`get` (``getData``), :meth:`get_entry` (``getTimestamp``, with the writer), :meth:`keys`
(``getDataListName``), :meth:`subscribe` (``subscribeToMicroEvent``: the callback runs on every
write of the key, even when the value is unchanged). Every public method holds one
``threading.RLock``; callbacks run after the lock is released, synchronously in the writer's
thread (a simulated DCM has no notification thread pool).

ALMemory device paths (``Device/SubDeviceList/<J>/Position/Sensor/Value``) are aliases resolved
through the body's :class:`~molc.dsl.bodyspec.BodySpec`, so both names reach one slot.

Fast paths for the interpreter's tick loop: :meth:`slot` maps a key to an int once (at compile
time); :meth:`write_slot` / :meth:`read_slot` then index plain lists, with no string hashing;
and :meth:`tick_lists` hands the loop the lists themselves, which it writes while holding
:attr:`lock` (one acquisition per tick instead of one per write).
"""
from __future__ import annotations

import threading
from typing import Any, Callable, Iterable, NamedTuple

from ..dsl.bodyspec import BodySpec

#: the writer id of values the body publishes (sensor readings, initial motor commands)
BODY = "body"
#: the writer id of a slot never written (what :meth:`WorkingMemory.tick_lists` holds for it)
NO_WRITER = -1


def saw(seen: list[set[int] | None], s: int, wid: int) -> None:
    """Record ``wid`` among the writers seen of slot ``s`` in the seen list of
    :meth:`WorkingMemory.tick_lists` (what a direct writer does beside the value)."""
    got = seen[s]
    if got is None:
        seen[s] = {wid}
    else:
        got.add(wid)


class Entry(NamedTuple):
    value: Any
    writer: str | None  # atom id ("molecule.atom"), "body", or None if never written
    tick: int           # tick of the last write, -1 if never written


class WorkingMemory:
    """Keys -> values with writer and tick. Writers are registered strings (atom ids); the
    fast path stores their int ids."""

    def __init__(self, spec: BodySpec | None = None) -> None:
        self._lock = threading.RLock()
        self._aliases = dict(spec.aliases) if spec is not None else {}
        self._slots: dict[str, int] = {}
        self._names: list[str] = []
        self._values: list[Any] = []
        self._writer: list[int] = []
        self._tick: list[int] = []
        self._seen: list[set[int] | None] = []   # writers of the slot since clear_provenance
        self._subs: list[list[Callable[[str, Any], None]] | None] = []
        self._writer_ids: dict[str, int] = {}
        self._writer_names: list[str] = []
        self.writer_id(BODY)
        if spec is not None:
            self._extend((*spec.sensors, *spec.motors), ())

    @classmethod
    def laid_out(cls, spec: BodySpec | None, slot_keys: Iterable[str],
                 writer_names: Iterable[str]) -> "WorkingMemory":
        """``WorkingMemory(spec)``, then :meth:`slot` of every key and :meth:`writer_id` of
        every writer, in order, made in one go (a program's memory, which every run of it
        gets: a key at a time, each under the lock, it was most of a run's setup)."""
        mem = cls(spec)
        mem._extend(slot_keys, writer_names)
        return mem

    def _extend(self, keys: Iterable[str], writers: Iterable[str]) -> None:
        """:meth:`slot` of each of ``keys`` and :meth:`writer_id` of each of ``writers``, for
        a memory no other thread sees yet."""
        slots, names = self._slots, self._names
        for key in keys:
            k = self._aliases.get(key, key)
            if k not in slots:
                slots[k] = len(names)
                names.append(k)
        ids, known = self._writer_ids, self._writer_names
        for w in writers:
            if w not in ids:
                ids[w] = len(known)
                known.append(w)
        grown = len(names) - len(self._values)
        self._values += [None] * grown
        self._writer += [NO_WRITER] * grown
        self._tick += [-1] * grown
        self._seen += [None] * grown
        self._subs += [None] * grown

    # ------------------------------------------------------------- naming
    def resolve(self, key: str) -> str:
        return self._aliases.get(key, key)

    def writer_id(self, name: str) -> int:
        with self._lock:
            i = self._writer_ids.get(name)
            if i is None:
                i = self._writer_ids[name] = len(self._writer_names)
                self._writer_names.append(name)
            return i

    def writer_name(self, wid: int) -> str | None:
        return None if wid < 0 else self._writer_names[wid]

    def slot(self, key: str) -> int:
        """The slot of ``key`` (created, unwritten, if new)."""
        with self._lock:
            k = self._aliases.get(key, key)
            s = self._slots.get(k)
            if s is None:
                s = self._slots[k] = len(self._names)
                self._names.append(k)
                self._values.append(None)
                self._writer.append(NO_WRITER)
                self._tick.append(-1)
                self._seen.append(None)
                self._subs.append(None)
            return s

    def key_of(self, slot: int) -> str:
        return self._names[slot]

    def layout(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """The key of every slot (slot order) and every writer name (id order): a memory
        that creates them in these orders numbers them the same."""
        with self._lock:
            return tuple(self._names), tuple(self._writer_names)

    # ------------------------------------------------------------- public, string-keyed
    def insert(self, key: str, value: Any, writer: str = BODY, tick: int = -1) -> None:
        """``insertData``: create or overwrite ``key``, recording the writer and tick."""
        with self._lock:
            s = self.slot(key)
            wid = self.writer_id(writer)
        self.write_slot(s, value, wid, tick)

    def get(self, key: str) -> Any:
        """``getData``: the value of ``key``; ``KeyError`` if it was never written (as NAOqi
        raises for an unknown key)."""
        return self.get_entry(key).value

    def get_entry(self, key: str) -> Entry:
        with self._lock:
            s = self._slots.get(self.resolve(key))
            if s is None or self._writer[s] == NO_WRITER:
                raise KeyError(key)
            return Entry(_copy(self._values[s]), self.writer_name(self._writer[s]), self._tick[s])

    def __contains__(self, key: object) -> bool:
        with self._lock:
            s = self._slots.get(self.resolve(str(key)))
            return s is not None and self._writer[s] != NO_WRITER

    def keys(self) -> list[str]:
        """``getDataListName``: every key written so far, in slot order."""
        with self._lock:
            return [k for k, w in zip(self._names, self._writer) if w != NO_WRITER]

    def subscribe(self, key: str, callback: Callable[[str, Any], None]) -> Callable[[], None]:
        """Call ``callback(key, value)`` after every write of ``key``; returns an unsubscribe
        function."""
        with self._lock:
            s = self.slot(key)
            if self._subs[s] is None:
                self._subs[s] = []
            self._subs[s].append(callback)  # type: ignore[union-attr]

        def unsubscribe() -> None:
            with self._lock:
                subs = self._subs[s]
                if subs and callback in subs:
                    subs.remove(callback)
                    if not subs:
                        self._subs[s] = None
        return unsubscribe

    def writers_seen(self, key: str) -> set[str]:
        """The writers of ``key`` since :meth:`clear_provenance` (empty if none)."""
        with self._lock:
            s = self._slots.get(self.resolve(key))
            return self.slot_writers(s) if s is not None else set()

    # ------------------------------------------------------------- fast path
    @property
    def lock(self) -> threading.RLock:
        """The lock every public method holds; :meth:`tick_lists` writers hold it too."""
        return self._lock

    def tick_lists(self) -> tuple[list[Any], list[int], list[int], list[set[int] | None],
                                  list[list[Callable[[str, Any], None]] | None]]:
        """The slot lists (values, last writer id, tick, writer ids seen, subscribers) for a
        writer that updates them directly, as :meth:`write_slot` does, while holding
        :attr:`lock`, and calls the subscribers after releasing it (:meth:`notify`). Valid
        until the next :meth:`clear` or :meth:`clear_provenance`, which replace them."""
        return self._values, self._writer, self._tick, self._seen, self._subs

    def notify(self, written: Iterable[tuple[int, Any]]) -> None:
        """Run the subscribers of the (slot, value) writes made through :meth:`tick_lists`."""
        for s, value in written:
            for cb in list(self._subs[s] or ()):
                cb(self._names[s], value)

    def write_slot(self, s: int, value: Any, wid: int, tick: int) -> None:
        with self._lock:
            self._values[s] = value
            if self._writer[s] != wid:
                seen = self._seen[s]
                if seen is None:
                    self._seen[s] = {wid}
                else:
                    seen.add(wid)
                self._writer[s] = wid
            self._tick[s] = tick
            subs = self._subs[s]
        if subs:
            key = self._names[s]
            for cb in list(subs):
                cb(key, value)

    def write_slots(self, pairs: Iterable[tuple[int, Any]], wid: int, tick: int) -> None:
        """Many writes by one writer under one lock (the body's sensor readings)."""
        notify = []
        with self._lock:
            values, writer, ticks, subs = self._values, self._writer, self._tick, self._subs
            for s, value in pairs:
                values[s] = value
                if writer[s] != wid:
                    seen = self._seen[s]
                    if seen is None:
                        self._seen[s] = {wid}
                    else:
                        seen.add(wid)
                    writer[s] = wid
                ticks[s] = tick
                if subs[s]:
                    notify.append((s, value))
        for s, value in notify:
            for cb in list(self._subs[s] or ()):
                cb(self._names[s], value)

    def read_slot(self, s: int) -> Any:
        """The value in slot ``s`` (None if never written). Not copied: the tick loop owns the
        values it passes around and atoms do not mutate their inputs."""
        return self._values[s]

    def slot_written(self, s: int) -> bool:
        return self._writer[s] != NO_WRITER

    def slot_entry(self, s: int) -> tuple[Any, int, int]:
        with self._lock:
            return self._values[s], self._writer[s], self._tick[s]

    def slot_writers(self, s: int) -> set[str]:
        with self._lock:
            return {self._writer_names[w] for w in (self._seen[s] or ())}

    def clear_provenance(self) -> None:
        """Forget which writers were seen (start of a trial); values and last writers stay."""
        with self._lock:
            self._seen = [None if w == NO_WRITER else {w} for w in self._writer]

    def clear(self) -> None:
        """Forget every value (keys and slots stay valid)."""
        with self._lock:
            n = len(self._names)
            self._values = [None] * n
            self._writer = [NO_WRITER] * n
            self._tick = [-1] * n
            self._seen = [None] * n


def _copy(v: Any) -> Any:
    copy = getattr(v, "copy", None)
    return copy() if callable(copy) else v
