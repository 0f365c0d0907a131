"""The run store (issue 10, items 7-8): round trip, refusals that change nothing on disk, one
transaction per generation (a SIGKILL inside ``record`` loses that generation and nothing
else), identity dumps without wall-clock columns, and ``.mol`` dumps that parse and check."""
from __future__ import annotations

import hashlib
import math
import os
import pickle
import signal
import sqlite3
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from molc.api import check_source
from molc.dsl import nodes as n
from molc.dsl.mutate import Env, mutate
from molc.dsl.parser import parse
from molc.dsl.printer import print_module, print_molecule
from molc.evolve.dumps import write_dumps
from molc.evolve.store import (FILENAME, SCHEMA_VERSION, Born, Generation, RunStore, StoreError,
                               dump_for_identity)
from molc.interpreter.bodies.nao_spec import nao_body_spec
from molc.stdlib_atoms import standard_registry

MOLECULES = Path(__file__).parent.parent / "molecules"
FILES = ("reacting_to_resistance", "innate_games", "orienting_to_objects")
OPTIONS = {"actors": 4, "games": 6, "body": "nao", "assess": {"seconds": 2.0, "min_trials": 3}}


# ---------------------------------------------------------------- a small synthetic run

def _id(mol: n.Molecule) -> str:
    got = n.meta_get(mol.meta, "id")
    return got.value if isinstance(got, n.String) else mol.name  # as mutate names a parent


def _born(mol: n.Molecule, generation: int, parents=(), op=None, change=None) -> Born:
    return Born(_id(mol), mol.kind, mol.name, print_molecule(mol), tuple(parents), op, change,
                generation, mol.reflex)


def _offspring(module: n.Module, name: str, op: str, seed: int, generation: int):
    env = Env(standard_registry(plugins=False), nao_body_spec())
    m = mutate(module, np.random.default_rng(seed), op, env, molecule=name)
    child = m.module.molecule(m.molecule)
    parent = n.meta_get(child.meta, "parents").items[0].value
    return m.module, _born(child, generation, (parent,), op, m.description)


@pytest.fixture(scope="module")
def run():
    """The innate molecules of three packaged files, plus offspring: ``dup`` (a duplicate of
    reacting_to_resistance, born 0, moved to LTM at the end of generation 0), ``gone`` (a
    duplicate of orienting_to_objects, born 0, removed then) and ``late`` (born 1)."""
    mols = [m for f in FILES for m in parse((MOLECULES / f"{f}.mol").read_text()).molecules]
    module = n.Module(tuple(mols))
    initial = [_born(m, 0) for m in mols]
    module, dup = _offspring(module, "reacting_to_resistance", "duplicate", 1, 0)
    module, gone = _offspring(module, "orienting_to_objects", "duplicate", 2, 0)
    module, late = _offspring(module, "reacting_to_resistance", "duplicate", 3, 1)
    return {"initial": initial + [dup, gone], "dup": dup, "gone": gone, "late": late}


def _assessment(g: int, actors, games, ltm, scale: float = 1.0, **fields) -> Generation:
    """A generation with deterministic synthetic numbers for every actor x game."""
    rng = np.random.default_rng(g)
    names = {b.id: b.name for b in fields.pop("known")}
    trials, cells = [], []
    for k, a in enumerate(actors):
        for t in range(3):
            scores = {names[gm]: float(rng.normal()) for gm in games}
            trials.append({"trial": 3 * k + t, "initiator": f"{names[a]}.x", "molecule": names[a],
                           "ticks": 200, "seconds": 2.0, "ended_by": "time", "scores": scores,
                           "credited": {s: [f"{names[a]}.x"] for s in scores},
                           "activations": 17, "unit": f"u{k}"})
        for j, gm in enumerate(games):
            mean = math.nan if j == 0 and k == 0 else float(rng.normal()) * scale
            cells.append((a, gm, mean, 0.1, 3, bool(j % 2)))
    base = dict(generation=g, actors=tuple(actors), games=tuple(games), ltm=tuple(ltm),
                trials=tuple(trials), cells=tuple(cells),
                actor_fitness=tuple((a, float(i), 0.1 * i) for i, a in enumerate(actors)),
                game_fitness=tuple((gm, math.nan if i == 0 else float(i), 0.0)
                                   for i, gm in enumerate(games)),
                faults=({"molecule": actors[0], "atom": "climb", "line": 3, "col": 5, "tick": 9,
                         "message": "ZeroDivisionError: division by zero", "traceback": "tb"},),
                transfers=(), removed=(), born=(),
                states=tuple((a, pickle.dumps({"atoms": {"x": [g, i]}, "strengths": {}}))
                             for i, a in enumerate(actors)),
                counts={"trials": len(trials), "stable": 1, "budget_hit": 0},
                timings={"assess": 1.5, "vary": 0.25})
    base.update(fields)
    return Generation(**base)


def _text(known, actors, games, ltm) -> str:
    """A population module as the loop prints it, games first (the dumps follow its order)."""
    by_id = {b.id: parse(b.text).molecules[0] for b in known}
    mols = [by_id[i] for i in (*games, *actors)]
    mols += [n.replace(by_id[i], tags=by_id[i].tags + ("frozen",)) for i in ltm]
    return print_module(n.Module(tuple(mols)))


def _gen0(run, **kw) -> Generation:
    known = run["initial"] + [run["late"]]
    actors = [b.id for b in run["initial"] if b.kind == "actor"]
    games = [b.id for b in run["initial"] if b.kind == "game"]
    after = [a for a in actors if a not in (run["dup"].id, run["gone"].id)] + [run["late"].id]
    kw.setdefault("text", _text(known, after, games, [run["dup"].id]))
    return _assessment(0, actors, games, (), known=known, transfers=(run["dup"].id,),
                       removed=(run["gone"].id,), born=(run["late"],), **kw)


def _gen1(store: RunStore, run, **kw) -> Generation:
    actors, games, ltm = store.alive()
    known = run["initial"] + [run["late"]]
    kw.setdefault("text", _text(known, actors, games, ltm))
    return _assessment(1, actors, games, ltm, known=known, **kw)


def _filled(directory: Path, run, timings=None) -> RunStore:
    store = RunStore.create(directory, OPTIONS, 7, run["initial"])
    extra = {} if timings is None else {"timings": timings}
    store.record(_gen0(run, **extra))
    store.record(_gen1(store, run, **extra))
    return store


def _hashes(directory: Path) -> dict[str, str]:
    if not directory.exists():
        return {}
    return {str(p.relative_to(directory)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(directory.rglob("*")) if p.is_file()}


# ---------------------------------------------------------------- round trip

def test_round_trip(tmp_path: Path, run) -> None:
    store = RunStore.create(tmp_path / "r", OPTIONS, 7, run["initial"])
    assert store.last_generation() is None
    actors, games, ltm = store.alive()
    assert actors == [b.id for b in run["initial"] if b.kind == "actor"]
    assert games == [b.id for b in run["initial"] if b.kind == "game"] and ltm == []
    g0 = _gen0(run)
    store.record(g0)
    store.close()

    store = RunStore.open(tmp_path / "r", expect_options=OPTIONS, expect_seed=7)
    assert store.options == OPTIONS and store.seed == 7 and store.last_generation() == 0
    assert [s["at_generation"] for s in store.sessions()] == [None, 0]  # created, resumed
    dup, gone, late = run["dup"], run["gone"], run["late"]
    actors, games, ltm = store.alive()
    assert actors == [a for a in g0.actors if a not in (dup.id, gone.id)] + [late.id]
    assert games == list(g0.games) and ltm == [dup.id]
    mol = store.molecule(late.id)
    assert mol == {"id": late.id, "kind": "actor", "name": late.name, "text": late.text,
                   "parents": late.parents, "op": "duplicate", "change": late.change,
                   "born": 1, "removed": None, "ltm_at": None, "reflex": False}
    assert store.molecule(gone.id)["removed"] == 0 and store.molecule(dup.id)["ltm_at"] == 0
    assert store.members(0) == (list(g0.actors), list(g0.games), [])
    assert store.state(g0.actors[1]) == pickle.loads(dict(g0.states)[g0.actors[1]])
    assert store.state_generation(g0.actors[1]) == 0 and store.state(late.id) is None
    cells = store.cells(0)
    assert len(cells) == len(g0.cells)
    by_key = {(c[0], c[1]): c for c in g0.cells}
    for a, gm, mean, sem, k, stable in cells:
        want = by_key[(a, gm)]
        assert (sem, k, stable) == want[3:] and (mean == want[2] or
                                                 (math.isnan(mean) and math.isnan(want[2])))
    fit = store.fitness(0)
    assert fit["actors"] == {a: (f, p) for a, f, p in g0.actor_fitness}
    assert math.isnan(fit["games"][g0.games[0]][0]) and fit["games"][g0.games[1]] == (1.0, 0.0)
    assert store.trials(0) == list(g0.trials)
    assert store.faults(0) == [{"generation": 0, **g0.faults[0]}]
    assert store.transfers() == [(0, dup.id)]
    a0 = g0.actors[0]
    assert store.previous_cells([a0, "nobody"]) == {
        a0: {gm: mean for a, gm, mean, *_ in cells if a == a0}}
    assert store.previous_cells([a0], before=0) == {}
    # the lineage of the late offspring: itself, then its parent (innate: the root)
    chain = store.ancestry(late.id)
    assert [m["id"] for m in chain] == [late.id, late.parents[0]]
    assert chain[0]["change"] == late.change and chain[-1]["parents"] == ()
    with pytest.raises(KeyError):
        store.molecule("nope")
    assert store.lookup(late.id) == [late.id] and store.lookup(late.id[:-4]) == [late.id]
    assert store.lookup(late.name) == [late.id] and store.lookup("nope") == []
    [row] = store.generations()
    assert row["generation"] == 0 and row["actors"] == len(g0.actors)
    assert (row["births"], row["deaths"], row["transfers"], row["faults"]) == (1, 1, 1, 1)
    assert row["timings"] == g0.timings and row["counts"] == g0.counts
    assert row["f_a_best"] == len(g0.actors) - 1.0
    game = g0.games[1]
    means = [c[2] for c in g0.cells if c[1] == game and not math.isnan(c[2])]
    assert row["best"][game] == max(means) and row["mean"][game] == pytest.approx(np.mean(means))
    assert row["names"][game] == store.molecule(game)["name"]
    store.close()


def test_population_texts_best_and_an_ltm_loaded_at_creation(tmp_path: Path, run) -> None:
    frozen = replace(run["gone"], text=run["gone"].text.replace(" {", " frozen {", 1))
    initial = [b for b in run["initial"] if b.id != frozen.id] + [frozen]
    store = RunStore.create(tmp_path / "r", OPTIONS, 7, initial)
    assert store.alive()[2] == [frozen.id] and store.transfers() == [(-1, frozen.id)]
    assert frozen.id not in store.alive()[0] and store.molecule(frozen.id)["ltm_at"] == -1
    text = store.population_text()
    assert text == store.population_text(0) and parse(text).molecules == tuple(
        parse(b.text).molecules[0] for b in initial)  # as print_module would print them
    g0 = _assessment(0, [b.id for b in initial if b.kind == "actor" and b is not frozen],
                     [b.id for b in initial if b.kind == "game"], (frozen.id,), known=initial,
                     best={"actor": run["dup"].id, "game": None}, text="language 1\n# next\n")
    store.record(g0)
    assert store.best(0) == {"actor": run["dup"].id, "game": None}
    assert store.population_text() == store.population_text(1) == "language 1\n# next\n"
    assert store.state_blob(g0.actors[0]) == g0.states[0][1]
    with pytest.raises(KeyError):
        store.best(1)
    store.close()


# ---------------------------------------------------------------- one transaction per record

def test_record_out_of_order_is_refused(tmp_path: Path, run) -> None:
    store = RunStore.create(tmp_path / "r", OPTIONS, 7, run["initial"])
    before = dump_for_identity(store)
    with pytest.raises(StoreError, match="next is 0"):
        store.record(replace(_gen0(run), generation=1))
    assert dump_for_identity(store) == before
    store.record(_gen0(run))
    after = dump_for_identity(store)
    with pytest.raises(StoreError, match="store is at 0, next is 1"):
        store.record(_gen0(run))
    assert dump_for_identity(store) == after
    store.close()


@pytest.mark.parametrize("bad", ["removed_reflex", "unknown_member", "born_twice", "late_born",
                                 "thawed_ltm"])
def test_inconsistent_generation_writes_nothing(tmp_path: Path, run, bad: str) -> None:
    store = RunStore.create(tmp_path / "r", OPTIONS, 7, run["initial"])
    dup = run["dup"].id
    store.record(replace(_gen0(run), states=((dup, b"at transfer"),)))
    before = dump_for_identity(store)
    reflex = next(b.id for b in run["initial"] if b.reflex)
    g = {"removed_reflex": lambda g: replace(g, removed=(reflex,)),
         "unknown_member": lambda g: replace(g, actors=g.actors + ("nobody-0",)),
         "born_twice": lambda g: replace(g, born=(run["initial"][0],)),
         "late_born": lambda g: replace(g, born=(replace(run["late"], generation=3),)),
         "thawed_ltm": lambda g: replace(g, states=g.states + ((dup, b"learned on"),))}[bad]
    with pytest.raises(ValueError):
        store.record(g(_gen1(store, run)))
    assert dump_for_identity(store) == before and store.last_generation() == 0
    store.record(replace(_gen1(store, run), states=((dup, b"at transfer"),)))  # unchanged: fine
    assert store.state_generation(dup) == 0
    store.close()


# ---------------------------------------------------------------- refusals change nothing

def _other_run(d: Path, run) -> None:
    RunStore.create(d, {"actors": 9}, 1, run["initial"]).close()


def _a_file(d: Path, run) -> None:
    d.mkdir()
    (d / "notes.txt").write_text("mine\n")


def _a_plain_file(d: Path, run) -> None:
    d.write_text("not a directory\n")


@pytest.mark.parametrize("setup", [_other_run, _a_file, _a_plain_file],
                         ids=["other run", "a file", "not a directory"])
def test_create_refuses_a_used_directory(tmp_path: Path, run, setup) -> None:
    d = tmp_path / "r"
    setup(d, run)
    before = _hashes(d) if d.is_dir() else d.read_bytes()
    with pytest.raises(StoreError) as err:
        RunStore.create(d, OPTIONS, 7, run["initial"])
    assert "\n" not in str(err.value) and str(d) in str(err.value)
    assert (_hashes(d) if d.is_dir() else d.read_bytes()) == before


def test_create_makes_an_empty_or_new_directory(tmp_path: Path, run) -> None:
    (tmp_path / "empty").mkdir()
    for d in (tmp_path / "empty", tmp_path / "new" / "deeper"):
        RunStore.create(d, OPTIONS, 7, run["initial"]).close()
        assert sorted(p.name for p in d.iterdir()) == [FILENAME]  # no -wal, -shm, temporary


def _corrupt(path: Path) -> None:
    """Overwrite the middle of the file (b-tree pages) and keep the valid header."""
    data = bytearray(path.read_bytes())
    page = 4096
    assert len(data) >= 6 * page
    data[2 * page:len(data) - page] = b"\xa5" * (len(data) - 3 * page)
    path.write_bytes(bytes(data))


def _newer(path: Path) -> None:
    conn = sqlite3.connect(path)
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.close()


def _not_ours(path: Path) -> None:
    path.unlink()
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE t (x)")
    conn.commit()
    conn.close()


@pytest.mark.parametrize("spoil, message", [
    (lambda p: p.write_bytes(b"PK\x03\x04 not sqlite at all" * 40), "not an SQLite file"),
    (_corrupt, "corrupted"),
    (_newer, "newer molc"),
    (_not_ours, "not a molc run store"),
    (lambda p: p.unlink(), "no run store here"),
], ids=["not sqlite", "corrupted", "newer schema", "another sqlite file", "missing"])
@pytest.mark.parametrize("readonly", [False, True], ids=["resume", "report"])
def test_open_refuses_and_changes_nothing(tmp_path: Path, run, spoil, message: str,
                                          readonly: bool) -> None:
    d = tmp_path / "r"
    _filled(d, run).close()
    spoil(d / FILENAME)
    before = _hashes(d)
    with pytest.raises(StoreError, match=message) as err:
        RunStore.open(d, readonly=readonly)
    assert "\n" not in str(err.value)
    assert _hashes(d) == before


def test_open_refuses_a_directory_that_does_not_exist(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="no run store"):
        RunStore.open(tmp_path / "absent")
    assert not (tmp_path / "absent").exists()


@pytest.mark.parametrize("options, seed, message", [
    ({**OPTIONS, "actors": 5}, None, "option `actors` is 4 in the store, 5 here"),
    ({**OPTIONS, "assess": {"seconds": 3.0, "min_trials": 3}}, None, "option `assess.seconds`"),
    ({k: v for k, v in OPTIONS.items() if k != "body"}, None, "`body` is \"nao\" in the store "
                                                               "but absent here"),
    (None, 8, "seed 7, not 8"),
])
def test_open_refuses_another_run(tmp_path: Path, run, options, seed, message: str) -> None:
    d = tmp_path / "r"
    _filled(d, run).close()
    before = _hashes(d)
    with pytest.raises(StoreError, match=message.replace("(", r"\(").replace(")", r"\)")):
        RunStore.open(d, expect_options=options, expect_seed=seed)
    assert _hashes(d) == before
    RunStore.open(d, expect_options=OPTIONS, expect_seed=7).close()


def test_a_writer_waits_out_a_reader_opening_the_store(tmp_path: Path, run) -> None:
    """A reader holds the run's lock while it opens the store (``molc sweep --summary`` on a
    live sweep): a writer opening then waits for it instead of failing the run."""
    import fcntl
    import threading
    RunStore.create(tmp_path / "r", OPTIONS, 7, run["initial"]).close()
    fd = os.open(tmp_path / "r" / "run.sqlite", os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)  # as a reader's open holds it
    release = threading.Timer(0.3, os.close, (fd,))
    release.start()
    try:
        RunStore.open(tmp_path / "r").close()
    finally:
        release.join()


def test_one_writer_at_a_time_and_readers_beside_it(tmp_path: Path, run) -> None:
    store = RunStore.create(tmp_path / "r", OPTIONS, 7, run["initial"])
    with pytest.raises(StoreError, match="in use"):
        RunStore.open(tmp_path / "r")
    reader = RunStore.open(tmp_path / "r", readonly=True)  # e.g. molc report during a run
    assert reader.last_generation() is None
    store.record(_gen0(run))
    assert reader.last_generation() == 0 and reader.alive() == store.alive()
    with pytest.raises(StoreError, match="read-only"):
        reader.record(_gen1(reader, run))
    with pytest.raises(StoreError, match="not 8"):  # refused while the writer runs: no harm
        RunStore.open(tmp_path / "r", expect_seed=8, readonly=True)
    store.close()
    reader.close()
    RunStore.open(tmp_path / "r").close()
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == [FILENAME]


# ---------------------------------------------------------------- a kill inside record

CHILD = r"""
import os, pickle, signal, sys
from molc.evolve.store import RunStore
directory, generation, needle, count = sys.argv[1:5]
with open(generation, "rb") as f:
    g = pickle.load(f)
store = RunStore.open(directory)
seen = 0
def trace(sql):
    global seen
    if sql.lstrip().startswith(needle):
        seen += 1
        if seen == int(count):
            os.kill(os.getpid(), signal.SIGKILL)
store._conn.set_trace_callback(trace)
store.record(g)
if needle == "after":  # committed, never closed: the WAL holds generation 1
    os.kill(os.getpid(), signal.SIGKILL)
store.close()
"""


def _big_gen1(store: RunStore, run) -> Generation:
    """Generation 1 with enough trial rows that SQLite spills pages to the WAL before the
    commit: a kill then leaves uncommitted frames on disk that recovery must ignore."""
    g = _gen1(store, run)
    trial = dict(g.trials[0], credited={f"game{i}": [f"atom{j}" for j in range(20)]
                                        for i in range(20)})
    return replace(g, trials=tuple(dict(trial, trial=i) for i in range(1200)))


@pytest.fixture(scope="module")
def never_killed(tmp_path_factory: pytest.TempPathFactory, run):
    """The identity dump and the .mol dumps' hashes of the run the kill tests interrupt."""
    d = tmp_path_factory.mktemp("never_killed") / "r"
    store = RunStore.create(d, OPTIONS, 7, run["initial"])
    store.record(_gen0(run))
    store.record(_big_gen1(store, run))
    cache: dict = {}
    write_dumps(store, d, cache)
    identity = dump_for_identity(store)
    store.close()
    return identity, {"cache": cache, "hashes": {k: v for k, v in _hashes(d).items()
                                                 if k.endswith(".mol")}}


@pytest.mark.parametrize("needle, count, wal", [
    ("INSERT INTO trials", 1000, True),
    ("INSERT OR REPLACE INTO states", 1, True),
    ("COMMIT", 1, True),
    ("INSERT INTO cells", 1, False),
    ("never", 1, None),  # the control: not killed, generation 1 is there
    ("after", 1, None),  # killed after record returned, before close: generation 1 is there
])
def test_sigkill_inside_record_loses_that_generation_only(tmp_path: Path, run, never_killed,
                                                          needle: str, count: int, wal) -> None:
    d = tmp_path / "r"
    store = RunStore.create(d, OPTIONS, 7, run["initial"])
    store.record(_gen0(run))
    g1 = _big_gen1(store, run)
    at_zero = dump_for_identity(store)
    store.close()
    (tmp_path / "g1.pickle").write_bytes(pickle.dumps(g1))
    done = subprocess.run([sys.executable, "-c", CHILD, str(d), str(tmp_path / "g1.pickle"),
                           needle, str(count)], capture_output=True, text=True, timeout=120)
    if needle == "never":
        assert done.returncode == 0, done.stderr
    else:
        assert done.returncode == -signal.SIGKILL, done.stderr
        if wal:  # rows of generation 1 had reached the disk, uncommitted
            assert (d / f"{FILENAME}-wal").stat().st_size > 1_000_000
    store = RunStore.open(d)  # integrity_check passes, or open would refuse
    if wal is None:
        assert store.last_generation() == 1
    else:
        assert store.last_generation() == 0 and dump_for_identity(store) == at_zero
        store.record(g1)  # resumes where it stopped
    # the same store and dumps as a run that was never killed
    identity, dumps = never_killed
    assert dump_for_identity(store) == identity
    write_dumps(store, d, dumps["cache"])
    assert {k: v for k, v in _hashes(d).items() if k.endswith(".mol")} == dumps["hashes"]
    store.close()


# ---------------------------------------------------------------- identity without timings

def test_dump_for_identity_ignores_wall_clock_only(tmp_path: Path, run) -> None:
    a = _filled(tmp_path / "a", run, timings={"assess": 1.0})
    b = _filled(tmp_path / "b", run, timings={"assess": 99.0, "vary": 3.0})
    assert a.generations()[0]["timings"] != b.generations()[0]["timings"]
    text = dump_for_identity(a)
    assert text == dump_for_identity(b)
    assert "## meta (one, schema_version, molc_version, options, seed)" in text
    assert "## generations (generation, counts, best)" in text and "99.0" not in text
    c = RunStore.create(tmp_path / "c", OPTIONS, 7, run["initial"])
    g0 = _gen0(run)
    c.record(replace(g0, cells=g0.cells[:-1] + (g0.cells[-1][:2] + (0.5,) + g0.cells[-1][3:],)))
    c.record(_gen1(c, run))
    assert dump_for_identity(c) != text  # one cell differs: the dumps differ
    for s in (a, b, c):
        s.close()


# ---------------------------------------------------------------- .mol dumps

def test_dumps_parse_check_and_depend_on_the_store_only(tmp_path: Path, run) -> None:
    store = _filled(tmp_path / "r", run)
    paths = write_dumps(store, tmp_path / "r")
    names = [str(p.relative_to(tmp_path / "r")) for p in paths]
    assert names == ["population/gen-0000.mol", "population/gen-0001.mol", "ltm.mol", "best.mol"]
    for p in paths:
        text = p.read_text()
        diags, _ = check_source(text, p.name, body="nao")
        # (W0203, motors with several writers, comes with any duplicated molecule)
        bad = [d for d in diags if d.is_error or d.code == "W0204"]
        assert not bad, "\n".join(d.render(text) for d in bad)
    actors, games, ltm = store.members(1)
    pop = parse((tmp_path / "r" / "population" / "gen-0001.mol").read_text())
    # the molecules of the stored population module, in its order (games first here)
    assert [n.meta_get(m.meta, "id").value for m in pop.molecules] == games + actors + ltm
    assert [m.name for m in pop.molecules] == [
        m.name for m in parse(store.population_text(1)).molecules]
    cells = {(a, g): mean for a, g, mean, *_ in store.cells(1)}
    fit = store.fitness(1)
    for mol in pop.molecules:
        meta = {e.key: n.from_literal(e.value) for e in mol.meta}
        row = store.molecule(meta["id"])
        assert meta["parents"] == row["parents"] and meta["generation"] == row["born"]
        assert meta.get("op") == row["op"] and meta.get("change") == row["change"]
        if meta["id"] in actors:
            want = {store.molecule(g)["name"]: cells[(meta["id"], g)] for g in games
                    if not math.isnan(cells[(meta["id"], g)])}
            assert meta["fitness"] == want and meta["trials"] == 3
            assert meta["n"] == {store.molecule(g)["name"]: 3 for g in games}
            assert meta["actor_fitness"] == fit["actors"][meta["id"]][0]
        elif meta["id"] in ltm:
            assert "frozen" in mol.tags and meta["ltm"] == 0
    [frozen] = parse((tmp_path / "r" / "ltm.mol").read_text()).molecules
    assert n.meta_get(frozen.meta, "id").value == run["dup"].id and "frozen" in frozen.tags
    best = parse((tmp_path / "r" / "best.mol").read_text())
    for game in games:
        scored = [(m, a) for (a, g), m in cells.items() if g == game and not math.isnan(m)]
        winner = store.molecule(max(scored)[1])["name"]
        assert store.molecule(game)["name"] in n.from_literal(
            n.meta_get(best.molecule(winner).meta, "best_on"))
    # bytes depend on the store only: a reopened store, another directory, the same bytes
    first = _hashes(tmp_path / "r")
    store.close()
    store = RunStore.open(tmp_path / "r")
    write_dumps(store, tmp_path / "again")
    again = _hashes(tmp_path / "again")
    assert again == {k: v for k, v in first.items() if not k.startswith(FILENAME)}
    # a missing population file of an earlier generation is written again, the same
    (tmp_path / "r" / "population" / "gen-0000.mol").unlink()
    assert len(write_dumps(store, tmp_path / "r")) == 4
    assert _hashes(tmp_path / "r")["population/gen-0000.mol"] == first["population/gen-0000.mol"]
    store.close()


def test_numpy_values_and_a_seed_beyond_64_bits(tmp_path: Path, run) -> None:
    store = RunStore.create(tmp_path / "r", {"sizes": np.array([2, 3])}, 2**70 + 1,
                            run["initial"])
    g0 = _gen0(run)
    t = dict(g0.trials[0], ticks=np.int64(200), scores={"x": np.float32(0.5)},
             activations=np.int64(3))
    store.record(replace(g0, trials=(t,), counts={"trials": np.int64(1)},
                         faults=(dict(g0.faults[0], line=np.int64(3)),)))
    store.close()
    store = RunStore.open(tmp_path / "r", expect_options={"sizes": [2, 3]}, expect_seed=2**70 + 1)
    assert store.seed == 2**70 + 1 and store.options == {"sizes": [2, 3]}
    [trial] = store.trials(0)
    assert trial["ticks"] == 200 and trial["scores"] == {"x": 0.5} and trial["activations"] == 3
    assert store.generations()[0]["counts"] == {"trials": 1} and store.faults()[0]["line"] == 3
    store.close()


def test_dumps_parse_a_population_molecule_by_molecule_as_a_whole_parse_would(run) -> None:
    from molc.evolve.dumps import _Parser
    text = "# a run\n" + print_module(n.Module(tuple(
        parse(b.text).molecules[0] for b in run["initial"]))) + "\n# the end\n"
    parser = _Parser()
    assert parser.module(text, "<t>") == list(parse(text).molecules)
    assert len(parser.used) == len(run["initial"])
    glued = text.replace("}\n\n", "}\n")  # not canonical: one chunk of many molecules
    assert _Parser().module(glued, "<t>") == list(parse(glued).molecules)
