"""The one boundary between the interpreter and a robot: the :class:`Body` protocol.

Like a Gymnasium environment, a body declares its key namespace up front (``spec``) and is
driven by ``reset(seed)`` / ``write`` / ``step`` / ``read``. :func:`check_body` verifies the
promises the interpreter relies on, so a new body (or a changed one) fails loudly and early.
"""
from __future__ import annotations

from typing import Any, Callable, Collection, Mapping, Protocol, Sequence, Union, runtime_checkable

import numpy as np

from ...dsl.bodyspec import BodySpec

Value = Union[float, np.ndarray]
Readings = dict[str, Value]


@runtime_checkable
class Body(Protocol):
    """A simulated (or real) robot seen through working-memory keys.

    * ``reset(seed)`` puts the world back in its initial state, deterministically for an int
      ``seed`` (what it randomises, e.g. ball positions or sensor noise, comes from ``seed``
      alone), and returns the first readings. The interpreter resets trial k of a run with an
      int drawn from the run's seed tree (:func:`molc.interpreter.runtime.body_seed`), so a
      body needs no notion of trials or runs;
    * ``write(commands)`` sets motor targets (keys of ``spec.motors`` or their aliases), clipped
      to the key's bounds; an unknown key or a non-finite value raises ``ValueError``;
    * ``step()`` advances one control tick of ``spec.tick_seconds``;
    * ``read()`` returns every key of ``spec.sensors`` with its declared shape, all finite;
    * ``commands`` holds the clipped targets currently applied (canonical motor keys);
    * ``close()`` releases the simulator and may be called more than once.

    Optional fast path: ``reader(keys) -> Callable[[], list[Value]]``, built once for the keys a
    program reads, returns on each call the current values of exactly ``keys`` (aliases
    resolved), in order, bitwise equal to ``[read(keys)[k] for k in keys]`` at that moment (same
    types; a noisy body draws its noise as ``read`` would, so a run is the same with either).
    An unknown key raises ``ValueError`` when the reader is built; the reader stays valid across
    ``reset`` and, once the body is closed, raises what ``read`` raises. The interpreter goes
    through :func:`sensor_reader`, which falls back to ``read`` for a body without one.
    """

    spec: BodySpec

    @property
    def time(self) -> float: ...

    @property
    def commands(self) -> Mapping[str, float]: ...

    def reset(self, seed: int) -> Readings: ...

    def read(self, keys: Collection[str] | None = None) -> Readings:
        """Sensor readings: every key of the spec, or (with ``keys``) at least those keys."""

    def write(self, commands: Mapping[str, float]) -> None: ...

    def step(self) -> None: ...

    def close(self) -> None: ...


def resolve_commands(spec: BodySpec, commands: Mapping[str, float]) -> dict[str, float]:
    """Canonical motor key -> clipped float target; the shared validation of ``Body.write``."""
    out: dict[str, float] = {}
    for key, value in commands.items():
        canon = spec.resolve(key)
        ks = spec.motors.get(canon)
        if ks is None:
            hint = ", ".join(sorted(spec.motors)[:6])
            raise ValueError(f"{spec.name} body has no motor key {key!r} (motor keys look like: "
                             f"{hint}, ...)")
        v = float(value)
        if not np.isfinite(v):
            raise ValueError(f"motor command {key!r} must be finite, got {value!r}")
        if ks.low is not None and v < ks.low:
            v = ks.low
        if ks.high is not None and v > ks.high:
            v = ks.high
        out[canon] = v
    return out


def sensor_keys(spec: BodySpec, keys: Sequence[str]) -> list[str]:
    """The canonical sensor keys for ``keys`` (aliases resolved); ``ValueError`` names the unknown."""
    canon = [spec.resolve(k) for k in keys]
    unknown = [k for k, c in zip(keys, canon) if c not in spec.sensors]
    if unknown:
        hint = ", ".join(sorted(spec.sensors)[:6])
        raise ValueError(f"{spec.name} body has no sensor key {', '.join(map(repr, unknown))} "
                         f"(sensor keys look like: {hint}, ...)")
    return canon


def sensor_reader(body: Body, keys: Sequence[str]) -> Callable[[], list[Value]]:
    """A function giving the current values of ``keys`` in order: the interpreter's per-tick read.

    Uses ``body.reader(keys)`` when the body has one (see :class:`Body`), else reads through
    ``body.read(keys)``. A wrapper that overrides ``read`` but hands other attributes on to an
    inner body (``__getattr__``) would expose the inner body's reader and so bypass its own
    ``read``: a reader bound to another object than ``body`` is therefore not used.
    """
    make = getattr(body, "reader", None)
    if callable(make) and getattr(make, "__self__", body) is body:
        return make(keys)
    canon = sensor_keys(body.spec, keys)
    read = body.read

    def read_keys() -> list[Value]:
        readings = read(canon)
        return [readings[k] for k in canon]

    return read_keys


def _same(a: Readings, b: Readings) -> list[str]:
    return [k for k in a if k not in b or not np.array_equal(np.asarray(a[k]), np.asarray(b[k]))]


def _check_readings(spec: BodySpec, readings: Readings, where: str) -> list[str]:
    problems = []
    missing = sorted(set(spec.sensors) - set(readings))
    extra = sorted(set(readings) - set(spec.sensors))
    if missing:
        problems.append(f"{where}: sensor keys missing from readings: {missing[:8]}")
    if extra:
        problems.append(f"{where}: readings have keys not in spec.sensors: {extra[:8]}")
    for key, ks in spec.sensors.items():
        if key not in readings:
            continue
        value = np.asarray(readings[key])
        if value.shape != tuple(ks.shape):
            problems.append(f"{where}: {key} has shape {value.shape}, spec says {ks.shape}")
        elif not np.all(np.isfinite(value)):
            problems.append(f"{where}: {key} is not finite: {value!r}")
    return problems


def _bits(value: Any) -> tuple[Any, ...]:
    """What "bitwise equal" compares: the Python type, dtype, shape and bytes of a reading."""
    a = np.asarray(value)
    return type(value), a.dtype.str, a.shape, a.tobytes()


def _check_reader(body: Body, seed: int, commands: Mapping[str, float], steps: int = 3) -> list[str]:
    """``sensor_reader`` (so ``body.reader``, if any) against ``read`` on the same run, for a few
    key subsets, over ``steps`` ticks and across two resets made after the reader was built.
    Runs are compared rather than interleaved calls, since a noisy body draws noise per read."""
    spec = body.spec
    sensors = sorted(spec.sensors)
    subsets: list[list[str]] = [["sense/time"], sensors[:3], sensors[-3:],
                                sensors[::max(1, len(sensors) // 5)], sensors[::-1]]
    alias = next(((a, k) for a, k in spec.aliases.items() if k in spec.sensors), None)
    if alias is not None:
        subsets.append([alias[0], "sense/time", alias[1]])
    problems: list[str] = []

    def run(get: Callable[[], list[Value]]) -> list[list[Value]]:
        out = []
        body.reset(seed)
        body.write(commands)
        out.append(get())
        for _ in range(steps):
            body.step()
            out.append(get())
        body.reset(seed + 1)
        out.append(get())
        body.step()
        out.append(get())
        return out

    for keys in subsets:
        canon = [spec.resolve(k) for k in keys]
        try:
            fast = run(sensor_reader(body, keys))
            slow = run(lambda: [r[k] for r in (body.read(canon),) for k in canon])
        except Exception as exc:  # noqa: BLE001 - the checker reports, it does not crash
            problems.append(f"reader({keys[:4]}...) raised {type(exc).__name__}: {exc}")
            break
        for n, (got, want) in enumerate(zip(fast, slow)):
            if not isinstance(got, list) or len(got) != len(keys):
                what = f"a list of {len(got)}" if isinstance(got, list) else type(got).__name__
                problems.append(f"reader({keys[:4]}...) call {n} returned {what}, expected a "
                                f"list of {len(keys)}")
                break
            bad = [k for k, a, b in zip(keys, got, want) if _bits(a) != _bits(b)]
            if bad:
                problems.append(f"reader disagrees bitwise with read() at call {n} (reset, "
                                f"{steps} steps, reset, step) on {bad[:4]}")
                break
    try:
        sensor_reader(body, ["sense/__no_such_key__"])
    except ValueError:
        pass
    except Exception as exc:  # noqa: BLE001
        problems.append(f"reader(unknown key) raised {type(exc).__name__}, expected ValueError")
    else:
        problems.append("reader(unknown key) was accepted, expected ValueError at construction")
    return problems


def _raised(fn: Callable[[], Any]) -> type[BaseException] | None:
    try:
        fn()
    except Exception as exc:  # noqa: BLE001
        return type(exc)
    return None


def check_body(body: Body, steps: int = 20, seed: int = 12345, close: bool = True) -> list[str]:
    """Problems found in ``body`` (empty list: conforms). Closes the body at the end by default.

    Checks: spec keys match ``read()`` keys and shapes, values finite; ``reset`` returns the
    same namespace; ``reset(seed)`` is deterministic (same readings byte-for-byte after
    ``steps`` ticks of the same commands); time advances by ``tick_seconds``; out-of-range
    commands are clipped and unknown keys rejected with ``ValueError``; ``close`` is idempotent;
    :func:`sensor_reader` (the body's ``reader``, if any) agrees bitwise with ``read`` across
    steps and resets, rejects unknown keys when built, and after ``close`` raises as ``read`` does.
    """
    problems: list[str] = []
    spec = body.spec
    if not isinstance(spec, BodySpec):
        return [f"body.spec is {type(spec).__name__}, expected BodySpec"]
    if not spec.motors:
        problems.append("spec declares no motor keys")

    first = body.reset(seed)
    problems += _check_readings(spec, first, "reset()")
    problems += _check_readings(spec, body.read(), "read() after reset")
    if abs(body.time) > 1e-12:
        problems.append(f"time after reset is {body.time}, expected 0")

    # Mid-range commands for every motor (the same sequence twice).
    mid = {k: 0.5 * ((ks.low if ks.low is not None else -1.0) + (ks.high if ks.high is not None else 1.0))
           for k, ks in spec.motors.items()}

    def run(keys: list[str] | None = None) -> Readings:
        body.reset(seed)
        body.write(mid)
        for _ in range(steps):
            body.step()
        return body.read() if keys is None else body.read(keys)

    a = run()
    for subset in (["sense/time"], sorted(spec.sensors)[:3], sorted(spec.sensors)[-3:]):
        try:
            part = run(subset)
        except Exception as exc:  # noqa: BLE001 - the checker reports, it does not crash
            problems.append(f"read(keys) raised {type(exc).__name__}: {exc}")
            break
        missing = [k for k in subset if k not in part]
        if missing:
            problems.append(f"read({subset}) lacks {missing}")
        elif _same({k: part[k] for k in subset}, {k: a[k] for k in subset}):
            problems.append(f"read({subset}) disagrees with a full read()")
    t_expected = steps * spec.tick_seconds
    if abs(body.time - t_expected) > 1e-9:
        problems.append(f"time after {steps} steps is {body.time}, expected {t_expected}")
    problems += _check_readings(spec, a, f"read() after {steps} steps")
    b = run()
    diff = _same(a, b)
    if diff:
        problems.append(f"reset({seed}) is not deterministic: keys differ: {diff[:8]}")
    problems += _check_reader(body, seed, mid)

    # Clipping: far out of range both ways.
    for key, ks in list(spec.motors.items())[:4]:
        for value, bound in ((1e6, ks.high), (-1e6, ks.low)):
            if bound is None:
                continue
            try:
                body.write({key: value})
            except Exception as exc:  # noqa: BLE001 - a checker reports, it does not crash
                problems.append(f"write({key}={value}) raised {type(exc).__name__}: {exc}")
                continue
            got = body.commands.get(key)
            if got is None or abs(got - bound) > 1e-12:
                problems.append(f"write({key}={value}) not clipped to {bound}: commands has {got}")
    body.step()
    problems += _check_readings(spec, body.read(), "read() after extreme commands")

    for bad in ({"motor/__no_such_joint__": 0.0}, {next(iter(spec.motors), "x"): float("nan")}):
        try:
            body.write(bad)
        except ValueError:
            pass
        except Exception as exc:  # noqa: BLE001
            problems.append(f"write({bad}) raised {type(exc).__name__}, expected ValueError")
        else:
            problems.append(f"write({bad}) was accepted, expected ValueError")

    if close:
        try:
            after_close: Callable[[], list[Value]] | None = sensor_reader(body, ["sense/time"])
        except Exception as exc:  # noqa: BLE001
            problems.append(f"reader(['sense/time']) raised {type(exc).__name__}: {exc}")
            after_close = None
        try:
            body.close()
            body.close()
        except Exception as exc:  # noqa: BLE001
            problems.append(f"close() is not idempotent: {type(exc).__name__}: {exc}")
        if after_close is not None:
            by_read = _raised(lambda: body.read(["sense/time"]))
            by_reader = _raised(after_close)
            if by_read is not by_reader:
                name = by_reader.__name__ if by_reader else "nothing"
                problems.append(f"after close() the reader raised {name}, read() raised "
                                f"{by_read.__name__ if by_read else 'nothing'}")
    return problems
