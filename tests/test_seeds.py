"""The seed tree (interpreter/seeds.py): streams are keyed by names, never by position."""
import pytest

from molc.interpreter import seeds


def draws(seq, n=4):
    return seeds.generator(seq).random(n).tolist()


def test_same_path_same_stream_and_independent_of_siblings():
    a = draws(seeds.stream(3, "atom", "m", "climb"))
    # another atom added beside it does not change it
    seeds.stream(3, "atom", "m", "copy_of_climb")
    assert draws(seeds.stream(3, "atom", "m", "climb")) == a
    assert draws(seeds.stream(3, "atom", "m", "model")) != a
    assert draws(seeds.stream(4, "atom", "m", "climb")) != a


def test_paths_do_not_collide_by_concatenation_or_type():
    s = {tuple(draws(seeds.stream(0, *p))) for p in
         [("body", 1), ("body", "1"), ("body", 1, 0), ("trial", 1), ("body",), ()]}
    assert len(s) == 6


def test_trial_streams_are_not_shifted_runs():
    # the old rule reset the body with seed + trial: run s trial 1 was run s+1 trial 0
    assert draws(seeds.stream(0, "body", 1)) != draws(seeds.stream(1, "body", 0))


def test_words_are_stable_across_processes():
    # a fixed value: BLAKE2b, not Python's salted hash()
    assert seeds.name_word("climb") == int.from_bytes(
        __import__("hashlib").blake2b(b"climb", digest_size=8).digest(), "little")


@pytest.mark.parametrize("bad", [-1, 1.5, True, None])
def test_bad_names_and_seeds(bad):
    with pytest.raises((TypeError, ValueError)):
        seeds.name_word(bad)
    with pytest.raises(ValueError):
        seeds.root(bad)
