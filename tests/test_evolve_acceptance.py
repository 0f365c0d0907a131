"""Evolution works (issue 10, acceptance): on the planar arm, from the innate slow sweep, the
best and the mean actor fitness on the innate game rise over 20 generations, and rise more than
in control runs with random selection (same budget, same seeds). Several seeds; the aggregate
(median over seeds) is what is asserted, each seed's numbers are printed.

The game population is held at the innate game (``games=1``): the test is of selection and
variation of actors on a fixed game. With games evolving too, an actor's fitness sums its ranks
over games that may reward the opposite (a `min` mutant of the same game), which is the
experiments' subject (issue 12), not this test's."""
from __future__ import annotations

import statistics
from pathlib import Path

import pytest

from molc.evolve import loop
from molc.evolve.store import RunStore

ROOT = Path(__file__).parent.parent
ARM = ROOT / "molecules" / "arm" / "sweep.mol"
SEEDS = (101, 102, 103, 104, 105)
GENERATIONS = 20
GAME = "hand_motion"


def _curve(directory: Path) -> tuple[list[float], list[float]]:
    """Per generation, the best and the mean F(a, hand_motion) over the actors it credited."""
    store = RunStore.open(directory)
    try:
        game = next(i for i in store.alive()[1] if store.molecule(i)["name"] == GAME)
        best, mean = [], []
        for g in range(store.last_generation() + 1):
            xs = [c[2] for c in store.cells(g) if c[1] == game]
            best.append(max(xs))
            mean.append(statistics.fmean(xs))
        return best, mean
    finally:
        store.close()


def _run(tmp: Path, seed: int, selection: str) -> tuple[list[float], list[float]]:
    out = tmp / f"{selection}-{seed}"
    opts = loop.Options(body="arm", seconds=0.5, seed=seed, actors=8, games=1,
                        selection=selection, min_trials=2, max_trials=3,
                        sources=(str(ARM),))
    loop.start(out, opts, [(str(ARM), ARM.read_bytes())]).close()
    loop.evolve(out, GENERATIONS, workers=1)
    return _curve(out)


@pytest.mark.slow
def test_fitness_rises_against_random_selection(tmp_path: Path) -> None:
    gains = {"tournament": [], "random": []}
    for seed in SEEDS:
        for selection in gains:
            best, mean = _run(tmp_path, seed, selection)
            # the last three generations against the first: one lucky generation is not a rise
            gains[selection].append((statistics.fmean(best[-3:]) - best[0],
                                     statistics.fmean(mean[-3:]) - mean[0]))
            print(f"seed {seed} {selection}: best {best[0]:.3f} -> {best[-1]:.3f}, "
                  f"mean {mean[0]:.3f} -> {mean[-1]:.3f}")
    sel = gains["tournament"]
    ctl = gains["random"]
    med = lambda xs, i: statistics.median(x[i] for x in xs)  # noqa: E731
    print(f"median gain, best: {med(sel, 0):.3f} (random {med(ctl, 0):.3f}); "
          f"mean: {med(sel, 1):.3f} (random {med(ctl, 1):.3f})")
    assert med(sel, 0) > 0 and med(sel, 1) > 0
    assert med(sel, 0) > med(ctl, 0) and med(sel, 1) > med(ctl, 1)
    # and in most seeds, not only in the median
    assert sum(s[1] > c[1] for s, c in zip(sel, ctl)) >= len(SEEDS) // 2 + 1


@pytest.mark.slow
def test_sizes_stay_bounded_over_a_long_run_while_fitness_rises(tmp_path: Path) -> None:
    """Bloat control (issue 10, item 5) in a real run: 60 generations on the arm, every
    offspring within the bounds (atoms, own competing sources, own printed bytes) in every
    generation, and the best and mean F on the innate game higher at the end than at the start."""
    from molc.dsl.parser import parse
    from molc.evolve import vary
    out = tmp_path / "long"
    opts = loop.Options(body="arm", seconds=0.5, seed=7, actors=8, games=1, min_trials=2,
                        max_trials=3, sources=(str(ARM),))
    loop.start(out, opts, [(str(ARM), ARM.read_bytes())]).close()
    loop.evolve(out, 60, workers=1)
    _, _, env = loop._env("arm")
    params = opts.vary_params()
    store = RunStore.open(out)
    try:
        sizes = []
        for g in range(store.last_generation() + 1):
            module = parse(store.population_text(g))
            for mol in module.molecules:
                if store.molecule(loop._id(mol))["born"] > 0:
                    assert vary._bloat(module, mol, env, params) is None, (g, mol.name)
            sizes.append(max(len(m.atoms) for m in module.molecules))
    finally:
        store.close()
    best, mean = _curve(out)
    print(f"largest molecule per generation: {sizes}; best {best[0]:.3f} -> {best[-1]:.3f}, "
          f"mean {mean[0]:.3f} -> {mean[-1]:.3f}")
    assert max(sizes) <= params.max_atoms
    assert statistics.fmean(best[-5:]) > best[0] and statistics.fmean(mean[-5:]) > mean[0]
