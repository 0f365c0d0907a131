"""Issue 14: check and fmt under hostile input. Each test is built from one reproducer of the
audit, generated here (no megabyte files stored), with the exit code asserted."""
from __future__ import annotations

import json
import math
import os
import stat
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from molc.api import check_source, format_source
from molc.cli import cli
from molc.dsl import parser
from molc.dsl.checker import MAX_PARAM_MAGNITUDE, MAX_PER_CODE
from molc.dsl.diagnostics import MolError
from molc.dsl.parser import MAX_BYTES, MAX_EXPR_DEPTH, parse
from molc.dsl.printer import print_module
from molc.jsonout import dumps

ROOT = Path(__file__).parent.parent
RESISTANCE = ROOT / "molecules" / "reacting_to_resistance.mol"


def run(*args: str):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def codes(text: str) -> list[str]:
    diags, _ = check_source(text)
    return [d.code for d in diags]


# ---------------------------------------------------------------- 1. deep unary minus

def _minus(k: int) -> str:
    return "actor m { atom e = expr " + "-" * k + "1 { out v -> m/e } }\n"


@pytest.mark.parametrize("k", [MAX_EXPR_DEPTH + 1, 488, 20_000])
def test_deep_unary_minus_is_E0010_not_a_crash(tmp_path: Path, k: int) -> None:
    f = tmp_path / "neg.mol"
    f.write_text(_minus(k))
    for cmd in ("check", "fmt"):
        result = run(cmd, str(f))
        assert result.exit_code == 1
        assert "error[E0010]" in result.output


def test_unary_minus_within_the_depth_limit_parses_and_prints() -> None:
    for k in (1, 2, 3, MAX_EXPR_DEPTH):
        module = parse(_minus(k))
        (atom,) = module.molecules[0].atoms
        assert atom.transfer.expr.value == (-1.0) ** k  # an even count of `-` is +1
        assert parse(print_module(module)) == module
    assert codes(_minus(MAX_EXPR_DEPTH)).count("E0010") == 0


def test_negated_numbers_deep_inside_an_expression_count_toward_the_limit() -> None:
    # 60 brackets and 60 minus signs: neither reaches the limit alone, together they do
    text = "actor m { atom e = expr " + "[" * 60 + "-" * 60 + "1" + "]" * 60 + \
        " { out v -> m/e } }\n"
    with pytest.raises(MolError) as info:
        parse(text)
    assert info.value.diagnostics[0].code == "E0010"


# ---------------------------------------------------------------- 2. cost of diagnostics

def _writers(k: int) -> str:
    return "actor m {\n" + "".join(f"  atom a{i} = constant() {{ out value -> k/x }}\n"
                                   for i in range(k)) + "}\n"


def test_repeated_diagnostics_are_capped_with_how_many_more() -> None:
    k = 3 * MAX_PER_CODE
    diags, text = check_source(_writers(k))
    w0203 = [d for d in diags if d.code == "W0203"]
    assert len(w0203) == MAX_PER_CODE
    assert w0203[-1].notes[-1] == f"and {k - 1 - MAX_PER_CODE:,} more warning(s) [W0203] like " \
        "this, not shown"
    # each names a few writers and how many more, not all of them
    assert w0203[0].message.endswith(f"and {k - 5:,} more)")
    assert len(w0203[0].message) < 200


def test_error_count_survives_the_cap() -> None:
    text = "actor m {\n" + "".join(f"  atom a{i} = nosuchtype() {{}}\n" for i in range(200)) + "}\n"
    diags, _ = check_source(text)
    e0101 = [d for d in diags if d.code == "E0101"]
    assert len(e0101) == MAX_PER_CODE
    assert "150 more error(s) [E0101]" in e0101[-1].notes[-1]


def test_did_you_mean_among_many_keys_still_finds_the_typo() -> None:
    n = 3000  # far more keys than are scanned whole
    writers = "".join(f"  atom w{i} = constant() {{ out value -> q/w{i} }}\n" for i in range(n))
    reads = ("  atom r = expr a + b {\n    in a <- q/w1234x\n    in b <- xq/w2999\n"
             "    out value -> z/o\n  }\n")
    diags, _ = check_source("actor m {\n" + writers + reads + "}\n")
    helps = {d.message.split("`")[3]: d.help for d in diags if d.code == "E0108"}
    assert helps == {"q/w1234x": "did you mean `q/w1234`?", "xq/w2999": "did you mean `q/w2999`?"}


def test_many_diagnostics_on_one_long_line_render_a_window() -> None:
    srcs = " | ".join(["sense/LElbowRoll"] * 2000)
    text = f"actor m {{ atom e = expr a {{ in a <- {srcs} out value -> m/e }} }}\n"
    diags, source = check_source(text)
    assert [d.code for d in diags].count("W0205") == MAX_PER_CODE
    from molc.dsl.diagnostics import render_all
    rendered = render_all(diags, source)
    assert max(len(line) for line in rendered.splitlines()) < 400


def test_render_all_is_render_of_each() -> None:
    text = "actor a {\n\tatom x = hill_climbr() {}\r\n  atom y = nope() {}\n}\n"
    diags, source = check_source(text)
    from molc.dsl.diagnostics import render_all
    assert render_all(diags, source) == "\n".join(d.render(source) for d in diags)
    assert str(MolError(diags, source)) == render_all(diags, source)


# ---------------------------------------------------------------- 3. reading files

def test_check_refuses_non_regular_files_at_once(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.mol"
    os.mkfifo(fifo)  # nobody writes to it: reading would block forever
    for path, kind in ((str(fifo), "a FIFO"), ("/dev/zero", "a character device")):
        for cmd in ("check", "fmt"):
            result = run(cmd, path)
            assert result.exit_code == 2
            assert result.output.strip() == f"Error: cannot read {path}: {kind}, not a " \
                "regular file"
    result = run("check", str(tmp_path))
    # a directory means its regular .mol files (issue 13); this one holds only the FIFO
    assert result.exit_code == 2 and "no .mol file under" in result.output


def test_a_huge_file_is_refused_after_reading_at_most_the_limit(tmp_path: Path,
                                                                monkeypatch) -> None:
    big = tmp_path / "big.mol"
    with open(big, "wb") as fh:  # sparse: 3 GB that take no room
        fh.truncate(3_000_000_000)
    read = []
    real_open = os.fdopen

    def counting_fdopen(fd, *a, **kw):
        fh = real_open(fd, *a, **kw)
        real_read = fh.read

        def read_some(size=-1):
            read.append(size)
            return real_read(size)
        fh.read = read_some
        return fh
    monkeypatch.setattr(os, "fdopen", counting_fdopen)
    result = run("check", str(big))
    assert result.exit_code == 1
    assert "error[E0009]: file is 3,000,000,000 bytes" in result.output
    assert read == [MAX_BYTES + 1]


def test_parse_file_reads_the_same_way(tmp_path: Path) -> None:
    f = tmp_path / "big.mol"
    with open(f, "wb") as fh:
        fh.truncate(MAX_BYTES + 10)
    with pytest.raises(MolError) as info:
        parser.parse_file(str(f))
    assert info.value.diagnostics[0].code == "E0009"
    with pytest.raises(OSError):
        parser.parse_file("/dev/zero")


# ---------------------------------------------------------------- 4. signed zeros

def _zero_signs(node) -> list[float]:
    from molc.dsl import nodes as n
    return [math.copysign(1.0, x.value) for x in node.walk()
            if isinstance(x, (n.Num, n.Number)) and x.value == 0]


def test_fmt_keeps_the_sign_of_zero(tmp_path: Path) -> None:
    text = ("actor m {\n  atom e = expr atan2(0, -0) + (-0) ** 2 + -0.0 * x + 2 ** -0 + x[-0] {\n"
            "    in x <- sense/LElbowRoll\n    out v -> m/e\n  }\n"
            "  atom c = constant(value=-0.0) {\n    out value -> m/c\n  }\n}\n")
    module = parse(text)
    out = format_source(text)
    assert "atan2(0, -0) + (-0) ** 2 + -0 * x + 2 ** -0 + x[-0]" in out
    assert "constant(value=-0.0)" in out
    again = parse(out)
    assert again == module and _zero_signs(again) == _zero_signs(module)
    assert _zero_signs(module) == [1.0] + [-1.0] * 6
    assert format_source(out) == out
    f = tmp_path / "z.mol"
    f.write_text(text)
    assert run("fmt", "-w", str(f)).exit_code == 0
    assert f.read_text() == out


def test_atan2_of_the_formatted_text_means_the_same() -> None:
    from molc.dsl.expressions import compile_expr
    text = "actor m { atom e = expr atan2(0, -0) { out v -> m/e } }\n"
    before = parse(text).molecules[0].atoms[0].transfer.expr
    after = parse(format_source(text)).molecules[0].atoms[0].transfer.expr
    assert float(compile_expr(before)({})) == pytest.approx(math.pi)
    assert float(compile_expr(after)({})) == pytest.approx(math.pi)


# ---------------------------------------------------------------- 5. fmt output over the limit

@pytest.fixture
def small_limit(monkeypatch):
    """A 4,000-byte limit, so that the reproducers stay small and fast."""
    monkeypatch.setattr(parser, "MAX_BYTES", 4000)
    return 4000


def test_fmt_refuses_a_canonical_form_over_the_limit(tmp_path: Path, small_limit) -> None:
    # atoms written on one line each, which the canonical layout spreads over four
    atoms = []
    i = 0
    while len("".join(atoms)) < small_limit - 200:
        atoms.append(f"atom a{i} = expr x {{ in x <- sense/HeadYaw out value -> k/e{i} }}\n")
        i += 1
    text = "actor m {\n" + "".join(atoms) + "}\n"
    assert len(text) <= small_limit and codes(text).count("E0009") == 0
    assert len(format_source(text).encode()) > small_limit
    f = tmp_path / "grows.mol"
    f.write_text(text)
    for args in (["fmt", "-w"], ["fmt"], ["fmt", "--check"]):
        result = run(*args, str(f))
        assert result.exit_code == 1
        assert "error[E0009]: the canonical form of this file would be" in result.output
        assert f.read_text() == text


def test_fmt_refuses_a_comment_only_file_that_would_grow(tmp_path: Path, small_limit) -> None:
    f = tmp_path / "comments.mol"
    f.write_text("#c\n" * (small_limit // 3))
    result = run("fmt", "-w", str(f))
    assert result.exit_code == 1 and "E0009" in result.output
    assert f.read_text() == "#c\n" * (small_limit // 3)


# ---------------------------------------------------------------- 6. fmt -w keeps identity

UNFORMATTED = "actor m {\natom e = expr 1 { out v -> m/e } }\n"


def test_fmt_w_writes_through_a_symlink_and_keeps_the_mode(tmp_path: Path) -> None:
    target = tmp_path / "real" / "a.mol"
    target.parent.mkdir()
    target.write_text(UNFORMATTED)
    target.chmod(0o644)
    link = tmp_path / "link.mol"
    link.symlink_to(target)
    inode = target.stat().st_ino
    result = run("fmt", "-w", str(link))
    assert result.exit_code == 0, result.output
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_text() == format_source(UNFORMATTED)
    assert stat.S_IMODE(target.stat().st_mode) == 0o644
    assert target.stat().st_ino != inode  # replaced atomically, beside the target
    assert sorted(p.name for p in target.parent.iterdir()) == ["a.mol"]  # no temporary left


def test_fmt_w_keeps_other_modes(tmp_path: Path) -> None:
    f = tmp_path / "a.mol"
    f.write_text(UNFORMATTED)
    f.chmod(0o640)
    assert run("fmt", "-w", str(f)).exit_code == 0
    assert stat.S_IMODE(f.stat().st_mode) == 0o640


@pytest.mark.skipif(os.geteuid() != 0, reason="giving a file to another user needs root")
def test_fmt_w_keeps_the_owner(tmp_path: Path) -> None:
    f = tmp_path / "a.mol"
    f.write_text(UNFORMATTED)
    os.chown(f, 12345, 23456)
    assert run("fmt", "-w", str(f)).exit_code == 0
    assert (f.stat().st_uid, f.stat().st_gid) == (12345, 23456)


def test_fmt_w_rewrites_in_place_where_the_owner_cannot_be_kept(tmp_path: Path,
                                                                  monkeypatch) -> None:
    f = tmp_path / "a.mol"
    f.write_text(UNFORMATTED)
    os.chown(f, os.getuid(), os.getgid())
    inode = f.stat().st_ino

    def no_chown(*a):
        raise PermissionError(1, "Operation not permitted")
    real_fstat = os.fstat

    def other_owner(fd):  # the temporary file seems to belong to someone else
        st = real_fstat(fd)
        return os.stat_result((st.st_mode, st.st_ino, st.st_dev, st.st_nlink, st.st_uid + 1,
                               *tuple(st)[5:]))
    monkeypatch.setattr(os, "fchown", no_chown)
    monkeypatch.setattr(os, "fstat", other_owner)
    assert run("fmt", "-w", str(f)).exit_code == 0
    monkeypatch.undo()
    assert f.stat().st_ino == inode and f.read_text() == format_source(UNFORMATTED)
    assert [p.name for p in tmp_path.iterdir()] == ["a.mol"]


def test_fmt_w_keeps_hard_links(tmp_path: Path) -> None:
    f = tmp_path / "a.mol"
    f.write_text(UNFORMATTED)
    other = tmp_path / "b.mol"
    os.link(f, other)
    assert run("fmt", "-w", str(f)).exit_code == 0
    assert other.read_text() == f.read_text() == format_source(UNFORMATTED)
    assert os.path.samefile(f, other)


# ---------------------------------------------------------------- 10. parameters

def test_hill_climber_with_a_range_numpy_refuses_fails_check() -> None:
    text = ("actor m {\n  atom c = hill_climber(low=-1e308, high=1e308) {\n"
            "    in reward <- sense/HeadYaw\n    out params -> m/p\n  }\n"
            "  atom d = motor(joints=[HeadYaw]) {\n    in command <- m/p\n  }\n}\n")
    diags, _ = check_source(text)
    assert [(d.code, d.line) for d in diags if d.is_error] == [("E0105", 2), ("E0105", 2)]
    assert "must lie within ±1e+15" in [d for d in diags if d.is_error][0].message


def _boundary_values(spec, joints):
    from molc.stdlib_atoms.contract import ParamKind as K
    k = spec.kind
    lo = spec.low if spec.low is not None else -MAX_PARAM_MAGNITUDE
    hi = spec.high if spec.high is not None else MAX_PARAM_MAGNITUDE
    if k in (K.FLOAT, K.INT):
        vals = [lo, hi, 0.0 if lo <= 0 <= hi else lo]
        if k is K.INT:
            vals = [math.ceil(v) if v == lo else math.floor(v) for v in vals]
        return list(dict.fromkeys(vals))
    if k is K.BOOL:
        return [False, True]
    if k is K.ENUM:
        return list(spec.choices)
    if k is K.JOINT:
        return [joints[0], joints[-1]]
    if k is K.JOINTS:
        return [tuple(joints[:max(1, spec.min_len)]),
                tuple(joints[:spec.max_len or len(joints)])]
    longest = spec.max_len or spec.min_len + 3
    if k is K.FLOATS:
        return [tuple([lo] * spec.min_len), tuple([hi] * longest)]
    if k is K.STR:
        return ["", "x"]
    return [tuple(["a/b"] * max(1, spec.min_len))]  # KEYS


def test_every_atom_type_builds_at_the_bounds_check_accepts() -> None:
    """Every pair of parameters of every registry type at the boundary values its ParamSpecs
    (and the checker's magnitude limit) accept: construction never fails."""
    import itertools
    from molc.interpreter.bodies.nao_spec import nao_body_spec
    from molc.stdlib_atoms import standard_registry
    from molc.stdlib_atoms.contract import AtomContext
    from molc.dsl.checker import _magnitude_problem
    registry, body = standard_registry(), nao_body_spec()
    joints = tuple(body.joints)
    failures, built = [], 0
    for t in registry:
        if t.name == "expr":  # built from an expression, not from parameters
            continue
        values = {p.name: _boundary_values(p, joints) for p in t.params}
        base = {p.name: values[p.name][0] for p in t.params if p.required}
        combos = [{}] + [{a.name: va, b.name: vb}
                         for a, b in itertools.combinations(t.params, 2)
                         for va in values[a.name] for vb in values[b.name]]
        combos += [{p.name: v} for p in t.params for v in values[p.name]]
        ctx = AtomContext(joints=joints, tick_seconds=body.tick_seconds,
                          input_names=tuple(p.name for p in t.inputs) +
                          (("extra",) if t.variadic_inputs else ()),
                          output_names=tuple(p.name for p in t.outputs))
        for c in combos:
            params = {**base, **c}
            if any(t.param(k).problem(v, joints) or _magnitude_problem(t.param(k), v)
                   for k, v in params.items()):
                continue
            try:
                t(t.with_defaults(params), np.random.default_rng(0), ctx)
            except Exception as exc:  # noqa: BLE001 - what we look for
                failures.append((t.name, params, repr(exc)))
            built += 1
    assert built > 1000
    assert failures == []


# ---------------------------------------------------------------- 11. usage errors

def test_mutants_seed_must_be_non_negative() -> None:
    result = run("mutants", str(RESISTANCE), "--seed", "-1")
    assert result.exit_code == 2
    assert "--seed" in result.output and "Traceback" not in result.output


def test_mutants_out_under_a_regular_file(tmp_path: Path) -> None:
    afile = tmp_path / "afile"
    afile.write_text("x")
    result = run("mutants", str(RESISTANCE), "-n", "1", "--out", str(afile / "sub"))
    assert result.exit_code == 2
    assert result.output.strip().startswith(f"Error: --out {afile / 'sub'}: cannot make the "
                                            "directory:")
    assert len(result.output.strip().splitlines()) == 1


def test_mutants_out_unwritable(tmp_path: Path, monkeypatch) -> None:
    out = tmp_path / "ro"
    out.mkdir()
    monkeypatch.setattr(os, "access", lambda path, mode: not mode & os.W_OK)  # read-only
    result = run("mutants", str(RESISTANCE), "-n", "1", "--out", str(out))
    assert result.exit_code == 2
    assert result.output.strip() == f"Error: --out {out}: the directory is not writable"


def test_mutants_out_write_failure(tmp_path: Path, monkeypatch) -> None:
    def full(self, *a, **kw):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(Path, "write_text", full)
    result = run("mutants", str(RESISTANCE), "-n", "1", "--out", str(tmp_path / "m"))
    assert result.exit_code == 2
    assert result.output.strip().endswith("mutant-001.mol: No space left on device")


def test_fmt_w_in_an_unwritable_directory(tmp_path: Path, monkeypatch) -> None:
    f = tmp_path / "a.mol"
    f.write_text(UNFORMATTED)
    import tempfile

    def denied(*a, **kw):  # what mkstemp raises in a directory we may not write
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(tempfile, "mkstemp", denied)
    result = run("fmt", "-w", str(f))
    assert result.exit_code == 2
    assert result.output.strip() == f"Error: cannot write {f} (its directory {tmp_path}): " \
        "Permission denied"
    assert f.read_text() == UNFORMATTED


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only directory")
def test_fmt_w_in_a_read_only_directory(tmp_path: Path) -> None:
    f = tmp_path / "a.mol"
    f.write_text(UNFORMATTED)
    tmp_path.chmod(0o555)
    try:
        result = run("fmt", "-w", str(f))
    finally:
        tmp_path.chmod(0o755)
    assert result.exit_code == 2 and "cannot write" in result.output


def test_missing_file_is_one_line() -> None:
    result = run("check", "/no/such/file.mol")
    assert result.exit_code == 2
    assert result.output.strip() == "Error: cannot read /no/such/file.mol: No such file or " \
        "directory"


# ---------------------------------------------------------------- strict JSON

def _strict(text: str):
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def test_dumps_writes_null_for_nan_and_infinities() -> None:
    obj = {"a": math.nan, "b": [math.inf, -math.inf, 1.5], "c": (np.float64("nan"), 2),
           "d": np.array([1.0, np.nan]), "e": np.int64(3), "f": {"g": None, "h": True}}
    assert _strict(dumps(obj)) == {"a": None, "b": [None, None, 1.5], "c": [None, 2],
                                   "d": [1.0, None], "e": 3, "f": {"g": None, "h": True}}
    assert dumps({"x": 1}, indent=2) == json.dumps({"x": 1}, indent=2)


@pytest.mark.parametrize("args", [["atoms", "--json"], ["body", "--json"],
                                  ["body", "arm", "--json"]])
def test_json_commands_write_strict_json(args) -> None:
    result = run(*args)
    assert result.exit_code == 0
    _strict(result.stdout)


def test_check_json_is_strict(tmp_path: Path) -> None:
    f = tmp_path / "a.mol"
    f.write_text("actor a {\n  atom x = hill_climbr() {}\n}\n")
    result = run("check", "--format", "json", str(f))
    assert result.exit_code == 1
    assert _strict(result.stdout)["errors"] == 1
