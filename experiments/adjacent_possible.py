"""Experiment 5 of issue 12: the adjacent possible of games.

From the paper's centre-of-gravity game alone (``cog_motion`` of ``innate_games.mol``: move the
CoG as much as possible in 10 s) on the fixed-torso NAO, with the packaged actors of Fig. 4
(``reacting_to_resistance``) and Fig. 5 (``orienting_to_objects``) and games evolving: the
quasi-species of games evolution produces. Every game that ever lived is classified by what it
computes, i.e. by the atoms its fitness line depends on (the atoms upstream of the key it
reads, within the game): the body keys they read (CoG, vision coordinates or visibility, joint
angles, joint velocities or motor commands as the energy proxies, other sensors), keys of other
molecules, the fitness's sign, and the accumulation (path, delta, rate and variance measure
motion; sum, mean, min, max and last a level, which no expected class is). The classes are
the five games the paper expects (minimise CoG motion; CoG motion with a face in view; CoG
motion with little energy; retinal motion of an object; joint-space motion of a subset of
joints), the innate CoG game itself, and "other". Per class: when it first appeared, how many
were born, how many were alive at the end, and the longest-lived ones as canonical ``.mol`` text.

The simulated NAO has no face detector: "a face in view" is read as any ``vision/*/visible``
key (a salient object or a ball in the top camera's field of view). "Energy" is read as any
motor command or joint velocity key. Both stand-ins are stated in the output.
"""
from __future__ import annotations

import math
import re
import sys
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common as C  # noqa: E402
import ltmlib as L  # noqa: E402

NAME = "adjacent_possible"
RULES = ("variance", "normalised")
ACTOR_FILES = ("reacting_to_resistance.mol", "orienting_to_objects.mol")
#: the classes, in the paper's order, then the innate game and the rest
CLASSES = ("min_cog_motion", "cog_motion_face_in_view", "cog_motion_little_energy",
           "retinal_motion_of_object", "joint_space_motion", "cog_motion", "other")
EXPECTED = {
    "min_cog_motion": "1. Minimize the distance moved of the CofG.",
    "cog_motion_face_in_view": "2. Maximize distance moved of CoG while keeping a face in "
                               "the visual field",
    "cog_motion_little_energy": "3. Maximize distance moved of CoG while minimizing energy "
                                "required to move.",
    "retinal_motion_of_object": "4. Maximize distance moved in retinal coordinates of a "
                                "visual object.",
    "joint_space_motion": "5. Maximize distance moved in joint angle space of a subset of "
                          "joints.",
    "cog_motion": "the innate game: maximize distance moved of the CoG",
    "other": "anything else",
}
#: the accumulations that measure motion (a change of what is read), not a level
MOTION_OPS = ("path", "delta", "rate", "variance")
#: how many representative games per class are dumped as text
SHOWN = 2


def innate_source() -> tuple[str, str]:
    """(name, text) of the innate molecules: the packaged actors (without their games) and
    the centre-of-gravity game."""
    from molc.dsl import nodes as n
    from molc.dsl.parser import parse
    from molc.dsl.printer import print_module
    mols = []
    for f in ACTOR_FILES:
        mols += [m for m in parse((L.MOLECULES / f).read_text(), f).molecules
                 if m.kind == "actor"]
    games = parse((L.MOLECULES / "innate_games.mol").read_text(), "innate_games.mol")
    mols += [m for m in games.molecules if m.name == "cog_motion"]
    return ("cog_start.mol", print_module(n.Module(molecules=tuple(mols))))


def base_options(quick: bool) -> dict[str, Any]:
    """Fixed-torso NAO; the paper's 10 s trials (0.5 s in the quick grid)."""
    return dict(body="nao", mode="fixed", seconds=0.5 if quick else 10.0,
                actors=3 if quick else 6, games=3 if quick else 6, min_trials=2,
                max_trials=2 if quick else 3, fixation=3)


def specs(seeds: Sequence[int], quick: bool) -> list[Any]:
    from molc.evolve.loop import Options
    from molc.evolve.sweep import RunSpec
    src = innate_source()
    rules = RULES[:1] if quick else RULES
    return [RunSpec(name=f"{rule}.seed{s}",
                    options=Options(**base_options(quick), game_fitness=rule, seed=s,
                                    sources=(src[0],)), sources=(src,))
            for rule in rules for s in seeds]


# ---------------------------------------------------------------- what a game computes

_JOINT = re.compile(r"^sense/([A-Z][A-Za-z]+)$")


def upstream(game: Any, registry: Any, spec: Any) -> list[Any]:
    """The game's atoms its fitness line depends on (those writing the key it reads, then
    those writing what they read, ...), in the molecule's order."""
    from molc.dsl.params import written_keys
    writes = {a.name: {spec.resolve(k) for k in written_keys(a, registry)} for a in game.atoms}
    wanted = {spec.resolve(game.fitness.key)} if game.fitness is not None else set()
    used: set[str] = set()
    grown = True
    while grown:
        grown = False
        for a in game.atoms:
            if a.name not in used and writes[a.name] & wanted:
                used.add(a.name)
                wanted |= {spec.resolve(s.key) for i in a.inputs for s in i.sources}
                grown = True
    return [a for a in game.atoms if a.name in used]


def features(game: Any, registry: Any, spec: Any) -> dict[str, Any]:
    """What a game reads and how (see the module doc)."""
    from molc.dsl import nodes as n
    atoms = upstream(game, registry, spec)
    keys = sorted({spec.resolve(s.key) for a in atoms for i in a.inputs for s in i.sources})
    body = [k for k in keys if spec.owns(k)]
    joints = sorted({m.group(1) for k in body if (m := _JOINT.match(k))
                     and m.group(1) in spec.joints})
    ops, motion = [], False
    for a in atoms:
        if isinstance(a.transfer, n.TypedTransfer):
            params = {p.name: p.value for p in a.transfer.params}
            op = params.get("op")
            op = op.value if isinstance(op, (n.Symbol, n.String)) else None
            if a.transfer.type_name == "accumulate":
                op = op or "sum"
                motion |= op in MOTION_OPS
            ops.append(a.transfer.type_name + (f"({op})" if op else ""))
        else:
            ops.append("expr")
    return {
        "goal": game.fitness.goal if game.fitness is not None else None,
        "body_keys": body,
        "other_keys": [k for k in keys if not spec.owns(k)],
        "cog": "sense/com" in body,
        "vision_visible": sorted(k for k in body if k.startswith("vision/")
                                 and k.endswith("/visible")),
        "vision_coordinates": sorted(k for k in body if k.startswith("vision/")
                                     and not k.endswith("/visible")),
        "joints": joints,
        "energy": sorted(k for k in body if k.startswith("motor/") or k.endswith("/velocity")),
        "atoms": ops,
        "motion": motion,
    }


def classify(f: Mapping[str, Any]) -> str:
    """The class of a game from its :func:`features` (module doc). The five the paper expects
    and the innate one all measure motion (an accumulation of :data:`MOTION_OPS` upstream of
    the fitness); a game that scores a level (a sum or mean of the CoG) is "other"."""
    if f["goal"] is None or not f["motion"]:
        return "other"
    vision = f["vision_visible"] or f["vision_coordinates"]
    if f["cog"]:
        if f["goal"] == "min":
            return "other" if vision or f["joints"] or f["energy"] else "min_cog_motion"
        if f["vision_visible"]:
            return "cog_motion_face_in_view"
        if f["energy"]:
            return "cog_motion_little_energy"
        return "other" if vision or f["joints"] else "cog_motion"
    if f["goal"] == "max" and f["vision_coordinates"]:
        return "retinal_motion_of_object"
    if f["goal"] == "max" and f["joints"] and not vision:
        return "joint_space_motion"
    return "other"


def analyse_run(directory: Path, registry: Any, spec: Any, generations: int) -> dict[str, Any]:
    """Every game of the run with its class, birth, death (removed, LTM or alive at the end)
    and the generations it was in the population; per class, how many were alive each
    generation."""
    from molc.evolve.store import RunStore
    store = RunStore.open(directory, readonly=True)
    try:
        alive: dict[str, list[int]] = {}
        for g in range(generations):
            for i in store.members(g)[1]:
                alive.setdefault(i, []).append(g)
        games = []
        for i in sorted(alive, key=lambda i: (alive[i][0], i)):
            rec = store.molecule(i)
            f = features(L.molecule(store, i), registry, spec)
            games.append({"id": i, "name": rec["name"], "class": classify(f), "features": f,
                          "born": rec["born"], "removed": rec["removed"],
                          "ltm_at": rec["ltm_at"], "generations_alive": len(alive[i]),
                          "alive_at_end": alive[i][-1] == generations - 1
                          and rec["ltm_at"] is None, "op": rec["op"], "change": rec["change"],
                          "text": rec["text"]})
        per_generation = {c: [0] * generations for c in CLASSES}
        by_id = {x["id"]: x["class"] for x in games}
        for i, gens in alive.items():
            for g in gens:
                per_generation[by_id[i]][g] += 1
    finally:
        store.close()
    return {"games": games, "per_generation": per_generation}


def summarise(runs: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """Per class over the runs: in how many runs it appeared, its first generation, games
    born, alive at the end, moved to LTM, the longest life; and representative texts."""
    out = {}
    for c in CLASSES:
        per_run = {}
        chosen = []
        for name, r in runs.items():
            mine = [x for x in r["games"] if x["class"] == c]
            if not mine:
                continue
            per_run[name] = {"first_generation": min(x["born"] for x in mine),
                             "born": len(mine),
                             "alive_at_end": sum(x["alive_at_end"] for x in mine),
                             "to_ltm": sum(x["ltm_at"] is not None for x in mine),
                             "longest_life": max(x["generations_alive"] for x in mine)}
            chosen += [(-x["generations_alive"], x["born"], name, x) for x in mine]
        chosen.sort(key=lambda t: t[:3])
        shown, seen = [], set()
        for _, _, name, x in chosen:
            if x["text"] in seen:
                continue
            seen.add(x["text"])
            shown.append({"run": name, "id": x["id"], "born": x["born"],
                          "generations_alive": x["generations_alive"],
                          "alive_at_end": x["alive_at_end"], "features": x["features"],
                          "text": x["text"]})
            if len(shown) >= SHOWN:
                break
        out[c] = {"paper": EXPECTED[c], "runs_with_it": len(per_run), "by_run": per_run,
                  "representatives": shown}
    return out


def analyse(root: Path, names: Sequence[str], generations: int) -> dict[str, Any]:
    from molc.evolve.loop import _env
    registry, spec, _ = _env("nao")
    runs = {name: analyse_run(root / name, registry, spec, generations) for name in names}
    classes = summarise(runs)
    table = {name: {"games_ever": len(r["games"]),
                    "by_class": {c: sum(x["class"] == c for x in r["games"]) for c in CLASSES},
                    "per_generation": r["per_generation"]} for name, r in runs.items()}
    feature_counts: dict[str, int] = {}
    for r in runs.values():
        for x in r["games"]:
            for k in x["features"]["body_keys"]:
                feature_counts[k] = feature_counts.get(k, 0) + 1
    others: dict[str, int] = {}  # what the games of no expected class compute
    for r in runs.values():
        for x in r["games"]:
            if x["class"] == "other":
                f = x["features"]
                what = (f"{f['goal']} {' + '.join(f['body_keys'] + f['other_keys'])} by "
                        f"{', '.join(f['atoms'])}")
                others[what] = others.get(what, 0) + 1
    return {"classes": classes, "runs": table, "body_keys_read": feature_counts,
            "other_games": dict(sorted(others.items(), key=lambda kv: (-kv[1], kv[0]))),
            "games": {name: [{k: x[k] for k in ("id", "name", "class", "born", "removed",
                                                "ltm_at", "generations_alive", "op",
                                                "change")} | {"features": x["features"]}
                             for x in r["games"]] for name, r in runs.items()}}


def plot(data: Mapping[str, Any], path: Path) -> None:
    plt = C.pyplot()
    runs = data["results"]["runs"]
    names = list(runs)
    cols = min(3, len(names))
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.4 * rows), squeeze=False)
    for k, name in enumerate(names):
        ax = axes[k // cols][k % cols]
        per = runs[name]["per_generation"]
        gens = np.arange(data["generations"])
        ax.stackplot(gens, *[per[c] for c in CLASSES], labels=CLASSES,
                     colors=[f"C{i}" for i in range(len(CLASSES))])
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("generation")
        ax.set_ylabel("games alive, by class")
    for k in range(len(names), rows * cols):
        axes[k // cols][k % cols].axis("off")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles[::-1], labels[::-1], fontsize=7, loc="center right")
    fig.suptitle(f"Games descended from the CoG game\n(fixed NAO, {data['options']['seconds']:g} s "
                 f"trials, {data['generations']} generations)")
    fig.tight_layout(rect=(0, 0, 0.84, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    args = C.arguments(NAME, __doc__.split("\n\n")[0], seeds="0-1", quick_seeds="0",
                       argv=argv)
    generations = 2 if args.quick else 30
    cpu0 = L.cpu_seconds()
    specs_ = specs(args.seeds, args.quick)
    C.run_grid(args.out / "runs", specs_, generations, args.workers)
    results = analyse(args.out / "runs", [s.name for s in specs_], generations)
    data = C.clean({"experiment": NAME, "quick": args.quick, "generations": generations,
                    "seeds": args.seeds, "rules": sorted({s.options.game_fitness for s in specs_}),
                    "options": {**base_options(args.quick), "sources": [innate_source()[0]],
                                "actors_from": list(ACTOR_FILES)},
                    "stand_ins": {"face in view": "any vision/*/visible key",
                                  "energy": "any motor/* or */velocity key"},
                    "results": results, "cpu_seconds_this_call": L.cpu_seconds() - cpu0})
    C.write_outputs(args.out, NAME, data, plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
