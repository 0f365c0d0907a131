"""The cost of the LTM similarity (``molc.evolve.similarity``), and why it is computed the way
it is: side by side in one run, microseconds per pair of molecules for

- ``molc``: what the module does (atoms matched as a set, its own Zhang & Shasha loop, an
  atom-pair cache per call as ``penalties`` keeps it);
- ``molc-zss``: the same measure with the atom distances from the ``zss`` package;
- ``zss-tree`` / ``apted-tree``: one ordered tree edit distance over the whole canonical tree,
  from ``zss`` and from ``apted`` (the two packages the issue names);

and the seconds ``penalties`` takes for a population of 40 against an LTM of 20 (seeded
mutation chains), against the brute-force maximum over every pair (the same numbers, checked)
and with the cache of a previous call.

Inputs: every pair of the packaged molecules (``molecules/*.mol``), and a 16-atom molecule (the
bloat bound of ``VaryParams.max_atoms``) made by seeded A-type copies of
``reacting_to_resistance``, against its 15-atom parent and against itself with the atoms in
reverse order. ``zss`` and ``apted`` are not dependencies of molc: install them to compare
(``pip install zss apted``); a missing one is reported and skipped.

    python benchmarks/bench_similarity.py           # a table
    python benchmarks/bench_similarity.py --json    # one JSON object
"""
from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path
from typing import Callable

import numpy as np

from molc.dsl import nodes as n
from molc.dsl.mutate import Env, NotApplicable, mutate
from molc.dsl.parser import parse
from molc.evolve import similarity as sim
from molc.interpreter.bodies.nao_spec import nao_body_spec
from molc.stdlib_atoms import standard_registry

ROOT = Path(__file__).resolve().parent.parent


def packaged() -> list[n.Molecule]:
    return [m for f in sorted((ROOT / "molecules").glob("*.mol"))
            for m in parse(f.read_text(), str(f)).molecules]


def grown(atoms: int = 16, seed: int = 0) -> tuple[n.Molecule, n.Molecule]:
    """A molecule of ``atoms`` atoms grown by A-type copies, and its parent (one atom fewer)."""
    env = Env(standard_registry(plugins=False), nao_body_spec())
    module = parse((ROOT / "molecules" / "reacting_to_resistance.mol").read_text())
    rng = np.random.default_rng(seed)
    parent = module
    while len(module.molecule("reacting_to_resistance").atoms) < atoms:
        parent = module
        module = mutate(module, rng, "atom_copy", env, molecule="reacting_to_resistance").module
    return (module.molecule("reacting_to_resistance"),
            parent.molecule("reacting_to_resistance"))


def population(size: int, first_seed: int, steps: int = 10) -> list[n.Molecule]:
    """``size`` molecules of seeded mutation chains (``steps`` random operators) from the
    packaged files, the chain of seed s starting from file s mod the number of files."""
    env = Env(standard_registry(plugins=False), nao_body_spec())
    files = [parse(f.read_text(), str(f)) for f in sorted((ROOT / "molecules").glob("*.mol"))]
    out: list[n.Molecule] = []
    seed = first_seed
    while len(out) < size:
        rng, module = np.random.default_rng(seed), files[seed % len(files)]
        for _ in range(steps):
            try:
                module = mutate(module, rng, None, env).module
            except NotApplicable:
                break
        names = {m.name for m in out}
        out.extend(m for m in module.molecules if m.name not in names)
        seed += 1
    return out[:size]


def _penalties_by_brute_force(pop: list[n.Molecule], ltm: list[n.Molecule]) -> dict[str, float]:
    cache: dict = {}
    trees = [sim.canonical(m) for m in ltm]
    return {m.name: max((sim.similarity_of(sim.canonical(m), t, cache)
                         for t, l in zip(trees, ltm) if l.kind == m.kind), default=0.0)
            for m in pop}


def _whole_tree(package: str) -> Callable[[sim.Canonical, sim.Canonical], float] | None:
    try:
        if package == "zss":
            import zss

            def ted(a: sim.Tree, b: sim.Tree) -> int:
                return zss.distance(a, b, lambda t: t.children, lambda t: 1, lambda t: 1,
                                    lambda x, y: int(x.label != y.label))
        else:
            from apted import APTED, Config

            class _Config(Config):
                def rename(self, x, y):
                    return int(x.label != y.label)

                def children(self, t):
                    return list(t.children)

            def ted(a: sim.Tree, b: sim.Tree) -> int:
                return APTED(a, b, _Config()).compute_edit_distance()
    except ImportError:
        return None

    def similarity(a: sim.Canonical, b: sim.Canonical) -> float:
        return max(0.0, 1 - ted(a.tree(), b.tree()) / max(a.size, b.size))
    return similarity


def _molc_with_zss() -> Callable[[sim.Canonical, sim.Canonical], float] | None:
    try:
        import zss
    except ImportError:
        return None

    def similarity(a: sim.Canonical, b: sim.Canonical) -> float:
        original = sim.tree_distance

        def by_zss(x: sim.Tree, y: sim.Tree, cache: dict | None = None) -> int:
            return 0 if x == y else zss.distance(
                x, y, lambda t: t.children, lambda t: 1, lambda t: 1,
                lambda p, q: int(p.label != q.label))
        sim.tree_distance = by_zss
        try:
            return sim.similarity_of(a, b)
        finally:
            sim.tree_distance = original
    return similarity


def _per_pair(fn: Callable, pairs: list[tuple], repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        for a, b in pairs:
            fn(a, b)
        best = min(best, time.perf_counter() - t)
    return best / len(pairs) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()

    mols = packaged()
    big, parent = grown()
    reordered = n.replace(big, atoms=big.atoms[::-1])
    canon = {id(m): sim.canonical(m) for m in [*mols, big, parent, reordered]}
    cases = {
        "packaged pairs": [(canon[id(a)], canon[id(b)]) for a, b in itertools.product(mols, mols)],
        "16 atoms vs parent": [(canon[id(big)], canon[id(parent)])],
        "16 atoms vs reordered": [(canon[id(big)], canon[id(reordered)])],
    }
    methods: dict[str, Callable | None] = {
        "molc": lambda a, b: sim.similarity_of(a, b, {}),
        "molc-zss": _molc_with_zss(),
        "zss-tree": _whole_tree("zss"),
        "apted-tree": _whole_tree("apted"),
    }
    sizes = {"packaged mean nodes": float(np.mean([c.size for c in
                                                    (canon[id(m)] for m in mols)])),
             "16-atom nodes": canon[id(big)].size}
    t = time.perf_counter()
    for a, b in itertools.product(mols, mols):
        sim.similarity(a, b)
    end_to_end = (time.perf_counter() - t) / len(mols) ** 2 * 1e6
    results: dict[str, dict[str, float | None]] = {}
    values: dict[str, dict[str, float]] = {}
    for case, pairs in cases.items():
        results[case], values[case] = {}, {}
        for name, fn in methods.items():
            if fn is None:
                results[case][name] = None
                continue
            repeat = args.repeat if case == "packaged pairs" or name.startswith("molc") else 1
            results[case][name] = _per_pair(fn, pairs, repeat)
            values[case][name] = float(np.mean([fn(a, b) for a, b in pairs]))
    pop, ltm = population(40, 0), population(20, 1000)
    seconds = {}
    for name, fn in (("penalties", sim.penalties), ("brute force", _penalties_by_brute_force)):
        t = time.perf_counter()
        got = fn(pop, ltm)
        seconds[name] = time.perf_counter() - t
        seconds.setdefault("result", got)
    assert seconds.pop("result") == _penalties_by_brute_force(pop, ltm)
    cache: dict = {}
    sim.penalties(pop, ltm, cache=cache)
    t = time.perf_counter()
    sim.penalties(pop, ltm, cache=cache)
    seconds["penalties, cache of the previous call"] = time.perf_counter() - t
    out = {"us_per_pair": results, "mean_similarity": values, "sizes": sizes,
           "similarity_end_to_end_us_per_packaged_pair": end_to_end,
           "penalties_seconds_40_by_20": seconds,
           "population_atoms": [sum(len(m.atoms) for m in pop), sum(len(m.atoms) for m in ltm)]}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"canonical trees: packaged {sizes['packaged mean nodes']:.0f} nodes on average, "
          f"16-atom molecule {sizes['16-atom nodes']} nodes")
    print(f"similarity(a, b) from molecules (canonical trees built each call): "
          f"{end_to_end:,.0f} us per packaged pair")
    names = list(methods)
    print(f"{'us per pair':24}" + "".join(f"{m:>14}" for m in names))
    for case, row in results.items():
        print(f"{case:24}" + "".join(f"{'-' if v is None else f'{v:,.0f}':>14}"
                                     for v in row.values()))
    print(f"penalties of 40 molecules against an LTM of 20 (mutation chains of 10 steps, "
          f"{out['population_atoms'][0]} and {out['population_atoms'][1]} atoms):")
    for name, secs in seconds.items():
        print(f"  {name:40} {secs:8.2f} s")
    print(f"{'mean similarity':24}")
    for case, row in values.items():
        print(f"{case:24}" + "".join(f"{row[m]:>14.3f}" if m in row else f"{'-':>14}"
                                     for m in names))


if __name__ == "__main__":
    main()
