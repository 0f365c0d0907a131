"""Seeds as a tree: every random stream of a run is a child of one root, keyed by stable names.

A stream is named by a path of names (``("atom", "reacting_to_resistance", "climb")``,
``("body", "trial", 3)``), never by a position, so adding or deleting an atom leaves every other
atom's stream unchanged and a parent and its mutant share common random numbers. A name is a
``str`` or a non-negative ``int``; a string enters the ``SeedSequence`` spawn key as the
first 8 bytes of its BLAKE2b digest (an int as itself), so the tree does not depend on
Python's per-process string hashing and is the same in every worker.

>>> a = stream(7, "atom", "m", "climb")
>>> b = stream(7, "atom", "m", "climb")
>>> generator(a).random() == generator(b).random()
True
"""
from __future__ import annotations

import hashlib
from typing import Union

import numpy as np

Name = Union[str, int]

__all__ = ["Name", "root", "stream", "generator", "name_word"]


def name_word(name: Name) -> int:
    """The spawn-key word of one name: an int as itself, a string as 64 bits of its BLAKE2b."""
    if isinstance(name, bool) or not isinstance(name, (str, int)):
        raise TypeError(f"a stream name is a str or an int, not {type(name).__name__}")
    if isinstance(name, int):
        if name < 0:
            raise ValueError(f"a stream name that is an int must be >= 0, not {name}")
        return name
    digest = hashlib.blake2b(name.encode("utf-8"), digest_size=8).digest()
    return int.from_bytes(digest, "little")


def root(seed: int | np.random.SeedSequence) -> np.random.SeedSequence:
    """The root of a run's tree: ``SeedSequence(seed)`` (a SeedSequence is returned as is)."""
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"a seed is an integer >= 0, not {seed!r}")
    return np.random.SeedSequence(int(seed))


def stream(seed: int | np.random.SeedSequence, *names: Name) -> np.random.SeedSequence:
    """The child of ``seed``'s tree at the path ``names`` (the same path, the same stream)."""
    r = root(seed)
    return np.random.SeedSequence(r.entropy,
                                  spawn_key=tuple(r.spawn_key) + tuple(map(name_word, names)),
                                  pool_size=r.pool_size)


def generator(seq: np.random.SeedSequence) -> np.random.Generator:
    """A fresh ``numpy.random.Generator`` (PCG64) on the stream ``seq``."""
    return np.random.Generator(np.random.PCG64(seq))
