"""Static shapes, initiators and games (issue 8, point 8): what the runtime would trip on is
found by ``check``, on both bodies, and what cannot be known statically is never reported."""
from __future__ import annotations

import pytest

from molc.api import check
from molc.dsl.parser import parse
from molc.interpreter.bodies import get_body_spec

#: per body: a scalar sensor, a 2-vector sensor, a joint, a second joint
BODIES = {
    "nao": ("sense/HeadYaw", "vision/red_ball", "HeadYaw", "HeadPitch"),
    "arm": ("sense/Elbow", "sense/hand", "Elbow", "Shoulder"),
}
NEW = {"E0122", "E0123", "E0124", "E0125", "E0126", "W0206"}


def _game(scalar: str) -> str:
    return (f"game watch {{\n  atom e = expr x * x {{\n    in x <- {scalar}\n"
            "    out value -> watch/e\n  }\n  fitness max <- watch/e\n}\n")


def codes(text: str, body: str) -> list[str]:
    diags = check(parse(text), body=get_body_spec(body))
    return sorted(d.code for d in diags)


def diags_of(text: str, body: str, code: str):
    return [d for d in check(parse(text), body=get_body_spec(body)) if d.code == code]


@pytest.fixture(params=sorted(BODIES))
def body(request):
    return request.param


def test_the_issue_reproducer_vector_expr_into_a_motor_key_on_the_arm():
    text = ("actor a {\n  atom v = expr [s, s] {\n    in s <- sense/Elbow\n"
            "    out value -> motor/Elbow\n  }\n}\n" + _game("sense/Elbow"))
    (d,) = diags_of(text, "arm", "E0122")
    assert (d.line, d.col) == (4, 5)
    assert "2-vector" in d.message and "motor/Elbow" in d.message and "arm" in d.message
    assert "v[0]" in d.help and "motor" in d.help
    assert codes(text, "arm") == ["E0122"]


def test_vector_into_a_scalar_motor_key(body):
    scalar, vec, joint, _ = BODIES[body]
    for value in ("[s, s]", "[s, s, s]"):
        text = (f"actor a {{\n  atom v = expr {value} {{\n    in s <- {scalar}\n"
                f"    out value -> motor/{joint}\n  }}\n}}\n" + _game(scalar))
        assert codes(text, body) == ["E0122"]
    # a reduction or an index makes it one number
    for value in ("sum([s, s])", "[s, s][1]", "norm(v)", "v[0]", "mean(v) * 2"):
        text = (f"actor a {{\n  atom v = expr {value} {{\n    in s <- {scalar}\n"
                f"    in v <- {vec}\n    out value -> motor/{joint}\n  }}\n}}\n" + _game(scalar))
        assert [c for c in codes(text, body) if c in NEW] == [], value


def test_constant_shapes_are_known(body):
    scalar, _, joint, _ = BODIES[body]
    text = (f"actor a {{\n  atom c = constant(value=[1, 2, 3]) {{\n    out value -> motor/{joint}\n"
            "  }\n}\n" + _game(scalar))
    assert codes(text, body) == ["E0122"]
    one = text.replace("[1, 2, 3]", "[0.5]")
    assert codes(one, body) == []


def test_vector_key_into_a_scalar_port_directly_and_through_a_chain(body):
    scalar, vec, joint, _ = BODIES[body]
    direct = (f"actor a {{\n  atom h = hill_climber() {{\n    in reward <- {vec}\n"
              f"    out params -> a/p\n  }}\n  atom m = motor(joints=[{joint}]) {{\n"
              "    in command <- a/p\n  }\n}\n" + _game(scalar))
    (d,) = diags_of(direct, body, "E0123")
    assert "reward" in d.message and "2-vector" in d.message and "mean(v)" in d.help
    # the shape flows through a sensor atom (same shape as x) and a delay
    chain = direct.replace(f"in reward <- {vec}", "in reward <- a/late").replace(
        "  atom h =", f"  atom s = sensor() {{\n    in x <- {vec}\n    out value -> a/s\n  }}\n"
        "  atom d = delay(ticks=3) {\n    in x <- a/s\n    out value -> a/late\n  }\n  atom h =")
    assert [c for c in codes(chain, body) if c in NEW] == ["E0123"]
    fine = direct.replace(f"in reward <- {vec}", f"in reward <- {scalar}")
    assert codes(fine, body) == []


def test_motor_command_size_must_match_its_joints(body):
    scalar, vec, j1, j2 = BODIES[body]
    base = (f"actor a {{\n  atom m = motor(joints=[{j1}, {j2}]) {{\n    in command <- KEY\n"
            "  }\n}\n" + _game(scalar))
    assert codes(base.replace("KEY", vec), body) == []          # a 2-vector for 2 joints
    assert codes(base.replace("KEY", scalar), body) == []       # a scalar broadcasts
    three = (f"actor a {{\n  atom c = constant(value=[1, 2, 3]) {{\n    out value -> a/c\n  }}\n"
             f"  atom m = motor(joints=[{j1}, {j2}]) {{\n    in command <- a/c\n  }}\n}}\n"
             + _game(scalar))
    (d,) = diags_of(three, body, "E0123")
    assert "a 2-vector" in d.message and "3-vector" in d.message


def test_vector_fitness_key_is_an_error(body):
    scalar, vec, _, _ = BODIES[body]
    text = (f"actor a {{\n  atom s = sensor() {{\n    in x <- {scalar}\n    out value -> a/s\n"
            "  }\n}\n" f"game g {{\n  atom v = sensor() {{\n    in x <- {vec}\n"
            "    out value -> g/v\n  }\n  fitness max <- g/v\n}\n")
    (d,) = diags_of(text, body, "E0124")
    assert d.line == 12 and "mean(v)" in d.help and "averaged at run time" in d.help
    fixed = text.replace(f"in x <- {vec}", f"in x <- {scalar}")
    assert [c for c in codes(fixed, body) if c in NEW] == []


@pytest.mark.parametrize("index, bad", [("7", True), ("2", True), ("-1", True), ("1", False),
                                        ("0", False), ("1.4", False), ("i", False)])
def test_constant_index_bounds(body, index, bad):
    scalar, vec, joint, _ = BODIES[body]
    text = (f"actor a {{\n  atom v = expr b[{index}] {{\n    in b <- {vec}\n    in i <- {scalar}\n"
            f"    out value -> motor/{joint}\n  }}\n}}\n" + _game(scalar))
    found = diags_of(text, body, "E0125")
    assert bool(found) == bad, found
    if bad:
        assert "2-vector" in found[0].message and "0 to 1" in found[0].help


def test_index_bounds_in_conditions_and_of_vector_literals(body):
    scalar, vec, joint, _ = BODIES[body]
    text = (f"actor a {{\n  atom v = expr [s, s, s][3] {{\n    in s <- {scalar}\n"
            f"    out value -> motor/{joint}\n  }}\n}}\n" + _game(scalar))
    assert codes(text, body) == ["E0125"]
    cond = (f"actor a {{\n  atom s = sensor() {{\n    in x <- {vec}\n    out value -> a/s\n"
            "    when x[5] > 0\n  }\n}\n" + _game(scalar))
    assert "E0125" in codes(cond, body)


def test_unknown_shapes_are_never_reported(body):
    """A select's value, an expr over a key of unknown shape: nothing to report."""
    scalar, vec, joint, _ = BODIES[body]
    text = (f"actor a {{\n  atom c = select(mode=index) {{\n    in index <- {scalar}\n"
            f"    in p <- {vec}\n    in q <- {scalar}\n    out value -> a/c\n  }}\n"
            f"  atom v = expr c[9] {{\n    in c <- a/c\n    out value -> motor/{joint}\n  }}\n}}\n"
            + _game(scalar))
    assert [c for c in codes(text, body) if c in NEW] == []


def test_cycles_end(body):
    scalar, vec, joint, _ = BODIES[body]
    text = (f"actor a {{\n  atom s = sensor() {{\n    in x <- {scalar}\n    out value -> a/s\n  }}\n"
            "  atom p = expr q + s {\n    in q <- a/q\n    in s <- a/s\n    out value -> a/p\n  }\n"
            "  atom q = expr [p, p] {\n    in p <- a/p\n    out value -> a/q\n  }\n"
            f"  atom m = motor(joints=[{joint}]) {{\n    in command <- a/p\n  }}\n}}\n"
            + _game(scalar))
    assert [c for c in codes(text, body) if c in NEW] == []


def test_no_initiator_is_an_error_at_check_time(body):
    scalar, _, joint, _ = BODIES[body]
    text = ("actor a {\n  atom p = expr q + 1 {\n    in q <- a/q\n    out value -> a/p\n  }\n"
            "  atom q = expr p + 1 {\n    in p <- a/p\n    out value -> a/q\n  }\n"
            f"  atom m = motor(joints=[{joint}]) {{\n    in command <- a/p\n  }}\n}}\n"
            + _game(scalar))
    (d,) = diags_of(text, body, "E0126")
    assert (d.line, d.col) == (1, 1) and "sense/time" in d.help
    with_one = text.replace("in q <- a/q", f"in q <- {scalar}")
    assert [c for c in codes(with_one, body) if c in NEW] == []
    # an atom without inputs starts a trial too (the compiler's rule); a games-only file is a
    # library of games, not an error
    games_only = _game(scalar)
    assert codes(games_only, body) == []


def test_a_file_without_games_is_a_warning(body):
    scalar, _, joint, _ = BODIES[body]
    text = (f"actor a {{\n  atom m = motor(joints=[{joint}]) {{\n    in command <- {scalar}\n"
            "  }\n}\n")
    (d,) = check(parse(text), body=get_body_spec(body))
    assert d.code == "W0206" and not d.is_error and "game" in d.help
    assert codes(text + _game(scalar), body) == []
