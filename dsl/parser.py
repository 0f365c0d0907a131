"""Text to syntax tree: Lark's LALR parser with positions, and errors in the language's words.

Before Lark sees a file, cheap checks turn away what is not a molecule file at all (too large,
not UTF-8, binary, nested beyond ``MAX_DEPTH``), so that no input can exhaust the machine or
reach a recursion limit. Lark's exceptions are turned into :class:`Diagnostic` objects with
labels for the common mistakes; no exception other than :class:`MolError` leaves ``parse``.
"""
from __future__ import annotations

import bisect
import dataclasses
import difflib
import errno
import math
import os
import re
import stat
from functools import lru_cache
from importlib import resources
from typing import Any

from lark import Lark, Token, Transformer, Tree, UnexpectedCharacters, UnexpectedInput, UnexpectedToken, v_args
from lark.exceptions import VisitError
from lark.lark import PostLex

from . import nodes as n
from .diagnostics import Diagnostic, InternalError, MolError

MAX_BYTES = 1 << 20          # 1 MiB: far beyond any hand-written or evolved molecule file
#: how deep an expression's tree may nest (``not not x``, ``a ** b ** c``, ``a + b + ...``):
#: the tree's consumers (printer, ``transform``, ``==``, compiled expressions) recurse
MAX_EXPR_DEPTH = 100
#: brackets and braces open at once (a cheap guard before Lark); the printer opens at most one
#: bracket per level of an expression, inside two braces, so every checked tree reads back
MAX_DEPTH = 128
MAX_INT = 10 ** 15

KEYWORDS = ("language", "actor", "game", "atom", "meta", "fitness", "expr",
            "in", "out", "reg", "when", "max", "min")

#: How terminals are spelt to the user in "expected ..." lists.
TERMINAL_WORDS = {
    "NAME": "a name",
    "KEY": "a key (such as sense/LElbowRoll)",
    "NUMBER": "a number",
    "SIGNED_NUMBER": "a number",
    "INT": "a whole number",
    "STRING": 'a string ("...")',
    "KIND": "`actor` or `game`",
    "GOAL": "`max` or `min`",
    "COMPARE": "a comparison (<, <=, ==, ...)",
    "ADD_OP": "`+` or `-`",
    "MUL_OP": "`*`, `/` or `%`",
    "$END": "end of file",
}


@lru_cache(maxsize=1)
def grammar_text() -> str:
    return resources.files("molc.grammar").joinpath("molecule.lark").read_text(encoding="utf-8")


class _GluedWord(Exception):
    """A keyword lexed off the front of a longer word (``atomx``, ``actorfoo``, ``inx``)."""

    def __init__(self, keyword: Token, rest: Token) -> None:
        self.keyword = keyword
        self.rest = rest


_IDENT_CHARS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_")


class _KeywordBoundary(PostLex):
    """Lark matches a keyword without a word boundary where no name may stand (``atomx = ...``
    would read as ``atom x = ...``): refuse a keyword token glued to the token after it."""

    always_accept = ()

    def process(self, stream):
        prev = None
        for tok in stream:
            if (prev is not None and tok.start_pos == prev.end_pos and str(tok)[:1] in _IDENT_CHARS
                    and prev.type not in ("NAME", "KEY") and str(prev).isalpha()):
                raise _GluedWord(prev, tok)
            prev = tok
            yield tok


@lru_cache(maxsize=1)
def _lark() -> Lark:
    return Lark(grammar_text(), parser="lalr", lexer="contextual", propagate_positions=True,
                maybe_placeholders=True, postlex=_KeywordBoundary())


def parse(source: str | bytes, filename: str = "<string>") -> n.Module:
    """Parse ``.mol`` text (or raw bytes) into a :class:`Module`; raise :class:`MolError`."""
    text = decode(source, filename)
    _check_nesting(text, filename)
    try:
        tree = _lark().parse(text)
    except UnexpectedInput as exc:
        raise MolError([_syntax_diagnostic(exc, text, filename)], text) from None
    except _GluedWord as exc:
        raise MolError([_glued_diagnostic(text, exc.rest.start_pos, str(exc.keyword), filename)],
                       text) from None
    _check_tree_depth(tree, text, filename)
    builder = _Builder(filename)
    try:
        module = builder.transform(tree)
    except VisitError as exc:
        if isinstance(exc.orig_exc, _BuildProblem):
            raise MolError([exc.orig_exc.diagnostic], text) from None
        raise InternalError(f"building the tree of {filename} failed: {exc.orig_exc!r}") from exc
    return _attach_comments(module, text)


class ParseCache:
    """:func:`parse` of texts that share most of their molecules (a run's population, one
    generation after another), each molecule parsed once: the text is cut at its blank lines
    into a ``language`` header and one molecule per chunk (the layout the printer writes), each
    chunk's tree is kept by its text with spans counted from the chunk's first line, and the
    module is assembled from them with the spans moved to where each chunk stands. The result
    is :func:`parse`'s, spans and comments included (tested); a text laid out otherwise (no
    header, comments after the last molecule, a chunk that is not exactly one molecule, an
    error anywhere) is parsed whole. Only the last text's chunks are kept."""

    def __init__(self) -> None:
        #: chunk text -> (its tree, spans from the chunk's line 1; {line offset: tree moved})
        self._chunks: dict[str, tuple[n.Module, dict[int, n.Molecule]]] = {}
        #: chunks parsed, and chunks found parsed (the tests read them)
        self.parsed = self.found = 0

    def molecules(self) -> dict[str, n.Molecule]:
        """The molecules of the last text cut into chunks, by chunk: each ``parse(chunk)``'s
        one molecule (spans from the chunk's first line), for a cache of molecule texts."""
        return {chunk: tree.molecules[0] for chunk, (tree, _) in self._chunks.items()
                if len(tree.molecules) == 1}

    def parse(self, source: str | bytes, filename: str = "<string>") -> n.Module:
        """:func:`parse` of ``source`` (the same tree, and the same errors)."""
        module = self._assemble(decode(source, filename), filename)
        return parse(source, filename) if module is None else module

    def _chunk(self, chunk: str, filename: str,
               kept: dict[str, tuple[n.Module, dict[int, n.Molecule]]]) -> n.Module | None:
        """The tree of one chunk (kept in ``kept``), or None if it cannot stand on its own."""
        entry = kept.get(chunk) or self._chunks.get(chunk)
        if entry is None:
            try:
                tree = parse(chunk, filename)
            except MolError:
                return None
            entry = (tree, {})
            self.parsed += 1
        else:
            self.found += 1
        kept.setdefault(chunk, (entry[0], {}))  # its moved trees: those of this text
        return entry[0]

    def _assemble(self, text: str, filename: str) -> n.Module | None:
        chunks = text.split("\n\n")
        if len(chunks) < 2 or not chunks[0].startswith(("language", "#")):
            return None
        kept: dict[str, tuple[n.Module, dict[int, n.Molecule]]] = {}
        header = self._chunk(chunks[0], filename, kept)
        if header is None or header.molecules or header.footer:
            return None
        molecules = []
        line = chunks[0].count("\n") + 3
        for chunk in chunks[1:]:
            if not chunk.startswith(("actor", "game", "#")):
                return None  # a second header, blank lines: what the printer never writes
            tree = self._chunk(chunk, filename, kept)
            if tree is None or len(tree.molecules) != 1 or tree.comments or tree.footer:
                return None
            moved = kept[chunk][1]
            old = self._chunks.get(chunk)
            mol = moved.get(line - 1) or (old[1].get(line - 1) if old else None) or \
                _moved(tree.molecules[0], line - 1)
            moved[line - 1] = mol
            molecules.append(mol)
            line += chunk.count("\n") + 2
        self._chunks = kept
        last = molecules[-1].span
        if header.span is None or last is None:
            return None
        return n.Module(tuple(molecules), header.version, comments=header.comments,
                        span=n.Span(header.span.line, header.span.col, last.end_line,
                                    last.end_col))


def _moved(node: Any, lines: int) -> Any:
    """``node`` with every span ``lines`` lines further down (a tree, a tuple, or a value)."""
    if isinstance(node, n.Node):
        new = object.__new__(type(node))
        fields = new.__dict__
        for k, v in node.__dict__.items():
            if k == "span":
                fields[k] = None if v is None else \
                    n.Span(v.line + lines, v.col, v.end_line + lines, v.end_col)
            elif type(v) is tuple or isinstance(v, n.Node):
                fields[k] = _moved(v, lines)
            else:
                fields[k] = v
        return new
    if type(node) is tuple and any(isinstance(x, (n.Node, tuple)) for x in node):
        return tuple(_moved(x, lines) for x in node)
    return node


def parse_file(path: str) -> n.Module:
    """Read and parse a file (``OSError`` if it cannot be read: a usage error, not a text one)."""
    return parse(read_source(path), path)


_FILE_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
               (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
               (stat.S_ISSOCK, "a socket"))


def read_source(path: str) -> bytes:
    """The bytes of a molecule file, reading at most ``MAX_BYTES + 1`` of them.

    ``OSError`` if it cannot be read or is no regular file (a FIFO would block, ``/dev/zero``
    never ends); :class:`MolError` E0009 if it is too large. The file is opened without
    blocking, so a FIFO is refused at once rather than waiting for a writer."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(path, flags)
    with os.fdopen(fd, "rb") as fh:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            kind = next((w for test, w in _FILE_KINDS if test(info.st_mode)), "a special file")
            raise OSError(errno.EINVAL, f"{kind}, not a regular file")
        data = fh.read(MAX_BYTES + 1)
        if len(data) > MAX_BYTES:  # report the file's size, not how much of it was read
            raise _too_large(max(info.st_size, len(data)), path)
    return data


# ---------------------------------------------------------------- pre-checks

def _too_large(size: int, filename: str) -> MolError:
    return MolError([Diagnostic("E0009", f"file is {size:,} bytes; molecule files are limited "
                                f"to {MAX_BYTES:,} bytes", file=filename,
                                help="split the molecules across several files")])


def decode(source: str | bytes, filename: str) -> str:
    """Bytes to text, refusing what is too large, not UTF-8, or binary."""
    size = len(source) if isinstance(source, bytes) else len(source.encode("utf-8", "surrogatepass"))
    if size > MAX_BYTES:
        raise _too_large(size, filename)
    if isinstance(source, bytes):
        try:
            text = source.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = source.count(b"\n", 0, exc.start) + 1
            line_start = source.rfind(b"\n", 0, exc.start) + 1
            # the bytes before exc.start decode, so the column counts characters, as Lark does
            col = len(source[line_start:exc.start].decode("utf-8")) + 1
            byte = source[exc.start]
            raise MolError([Diagnostic("E0007", f"byte 0x{byte:02x} is not valid UTF-8",
                                       line, col, line, col + 1, file=filename,
                                       help="save the file as UTF-8")],
                           source.decode("utf-8", "replace")) from None
    else:
        text = source
    text = text.removeprefix("\ufeff")
    bad = re.search(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]", text)
    if bad:
        line, col = _line_col(text, bad.start())
        raise MolError([Diagnostic("E0008", f"control character U+{ord(bad.group()):04X}: this "
                                   "looks like a binary file, not molecule text", line, col,
                                   file=filename)], text)
    return text


def _line_col(text: str, offset: int) -> tuple[int, int]:
    line = text.count("\n", 0, offset) + 1
    return line, offset - (text.rfind("\n", 0, offset) + 1) + 1


_SCAN = re.compile(r'"(?:[^"\\\n]|\\.)*"?|#[^\n]*|[()\[\]{}]')
_OPENERS = re.compile(r"\b(atom|actor|game)\s+([A-Za-z_][A-Za-z0-9_]*)|\b(meta)\b")


def _brackets(text: str):
    """Yield (char, offset) for each bracket outside strings and comments."""
    for m in _SCAN.finditer(text):
        tok = m.group()
        if tok[0] in "()[]{}":
            yield tok, m.start()


def _check_nesting(text: str, filename: str) -> None:
    depth = 0
    for ch, offset in _brackets(text):
        if ch in "([{":
            depth += 1
            if depth > MAX_DEPTH:
                line, col = _line_col(text, offset)
                raise MolError([Diagnostic("E0010", f"brackets nested more than {MAX_DEPTH} deep",
                                           line, col, file=filename,
                                           help="split the expression into several atoms")], text)
        elif depth:
            depth -= 1


_CHAINS = frozenset({"or_expr", "and_expr", "comparison", "sum", "product"})
_OUTSIDE_EXPR = frozenset({"start", "header", "molecule", "tag", "meta", "meta_entry", "fitness",
                           "atom", "typed_transfer", "expr_transfer", "param", "input", "source",
                           "output", "register", "condition"})


def _check_tree_depth(tree: Tree, text: str, filename: str) -> None:
    """Refuse an expression (or literal) whose syntax tree would nest beyond ``MAX_EXPR_DEPTH``,
    measured as the checker measures the built tree (a leaf is 1; an operator chain
    ``a + b + c`` builds one level per operator; ``-2`` is one number, ``- -2`` two levels),
    without recursing."""
    depth: dict[int, int] = {}
    numbers: set[int] = set()  # parse nodes that build a Num: `2`, `-2`, `- -2`
    stack: list[tuple[Tree, bool]] = [(tree, False)]
    while stack:
        node, done = stack.pop()
        if not done:
            stack.append((node, True))
            stack.extend((c, False) for c in node.children if isinstance(c, Tree))
            continue
        if node.data in _CHAINS:  # left-deep: operand j > 0 hangs k - j levels below the top
            operands = [depth.pop(id(c)) if isinstance(c, Tree) else 1 for c in node.children
                        if not (isinstance(c, Token) and c.type in ("ADD_OP", "MUL_OP", "COMPARE"))]
            k = len(operands)
            d = max([k - 1 + operands[0]] + [k - j + operands[j] for j in range(1, k)])
        elif node.data == "number":
            numbers.add(id(node))
            d = 1
        elif node.data == "neg" and id(node.children[0]) in numbers:
            # `-2` is one number, but each further `-` is a level of the parse tree that
            # building it recurses through (488 of them overflowed the stack)
            child = node.children[0]
            d = depth.pop(id(child)) + (child.data == "neg")
            numbers.add(id(node))
        else:
            d = 1 + max((depth.pop(id(c)) for c in node.children if isinstance(c, Tree)),
                        default=0)
        if d > MAX_EXPR_DEPTH and node.data not in _OUTSIDE_EXPR:
            meta = node.meta
            line, col = (meta.line, meta.column) if not getattr(meta, "empty", True) else (1, 1)
            raise MolError([Diagnostic("E0010", f"expression nested more than {MAX_EXPR_DEPTH} "
                                       "deep", line, col, file=filename,
                                       help="split the expression into several atoms")], text)
        depth[id(node)] = d


def _open_blocks(text: str, upto: int) -> list[tuple[str, int]]:
    """The ``{`` blocks still open at ``upto``, innermost last, each with a label."""
    stack: list[tuple[str, int]] = []
    last_close = 0
    for ch, offset in _brackets(text[:upto]):
        if ch == "{":
            words = list(_OPENERS.finditer(text, last_close, offset))
            if words:
                w = words[-1]
                label = "meta block" if w.group(3) else f"{w.group(1)} `{w.group(2)}`"
            else:
                label = "block"
            stack.append((label, offset))
            last_close = offset + 1
        elif ch == "}":
            if stack:
                stack.pop()
            last_close = offset + 1
    return stack


_STATEMENTS = (n.Molecule, n.MetaEntry, n.Atom, n.Input, n.Output, n.Register, n.Fitness)


def _attach_comments(module: n.Module, text: str) -> n.Module:
    """Give each comment to a statement: on its last line (trailing) or the next one (leading),
    so that the printer can put it back and ``molc fmt`` keeps it."""
    comments = [(m.start(), m.group()) for m in _SCAN.finditer(text) if m.group().startswith("#")]
    if not comments:
        return module
    stmts = [x for x in module.walk() if isinstance(x, _STATEMENTS) and x.span is not None]
    stmts.sort(key=lambda x: (x.span.line, x.span.col))
    # indexes, so that attaching is O(comments * log statements), not their product
    starts = [(x.span.line, x.span.col) for x in stmts]
    by_end_line: dict[int, list[n.Node]] = {}
    for x in stmts:
        by_end_line.setdefault(x.span.end_line, []).append(x)
    line_starts = [0] + [m.end() for m in re.finditer("\n", text)]
    leading: dict[tuple, list[str]] = {}
    trailing: dict[tuple, list[str]] = {}
    footer: list[str] = []
    preamble: list[str] = []
    header = re.search(r"(?m)^[ \t]*language\b", text)
    for offset, comment in comments:
        line = bisect.bisect_right(line_starts, offset)
        col = offset - line_starts[line - 1] + 1
        comment = comment.rstrip()
        if header is not None and offset < header.start():
            preamble.append(comment)
            continue
        ends_here = [x for x in by_end_line.get(line, ()) if x.span.end_col <= col]
        if ends_here:
            best = max(ends_here, key=lambda x: (x.span.end_col, -x.span.line, -x.span.col))
            trailing.setdefault(_key(best), []).append(comment)
            continue
        i = bisect.bisect_right(starts, (line, col))
        after = stmts[i] if i < len(stmts) else None
        if after is None:
            footer.append(comment)
        else:
            leading.setdefault(_key(after), []).append(comment)

    def attach(node: n.Node) -> n.Node:
        if isinstance(node, _STATEMENTS) and node.span is not None:
            k = _key(node)
            if k in leading or k in trailing:
                return dataclasses.replace(node, comments=tuple(leading.get(k, ())),
                                           trailing=tuple(trailing.get(k, ())))
        return node

    out = n.transform(module, attach)
    return dataclasses.replace(out, footer=tuple(footer), comments=tuple(preamble))


def _key(node: n.Node) -> tuple:
    return (type(node).__name__, node.span)


# ---------------------------------------------------------------- syntax errors

def _spell(term: str) -> str:
    if term in TERMINAL_WORDS:
        return TERMINAL_WORDS[term]
    try:
        pattern = _lark().get_terminal(term).pattern
    except KeyError:
        return term.lower()
    return f"`{pattern.value}`" if pattern.type == "str" else term.lower()


def _expected(terms: set[str]) -> list[str]:
    words = sorted({_spell(t) for t in terms}, key=lambda w: (not w.startswith("`"), w))
    return words


def _token_words(tok: Token) -> str:
    if tok.type == "$END":
        return "end of file"
    value = str(tok)
    return f"`{value[:40]}`"


def _previous_text(text: str, offset: int) -> str:
    """The last significant characters before ``offset`` (comments and spaces skipped)."""
    before = text[:offset]
    lines = before.split("\n")
    for line in reversed(lines):
        comment = next((m for m in _SCAN.finditer(line) if m.group().startswith("#")), None)
        code = (line if comment is None else line[:comment.start()]).rstrip()
        if code:
            return code
    return ""


def _syntax_diagnostic(exc: UnexpectedInput, text: str, filename: str) -> Diagnostic:
    if isinstance(exc, UnexpectedCharacters):
        ch = text[exc.pos_in_stream] if exc.pos_in_stream < len(text) else ""
        if ch == '"':
            return Diagnostic("E0002", "unterminated string", exc.line, exc.column, file=filename,
                              help='close the string with `"` on the same line')
        allowed = _expected(set(exc.allowed or ()))
        shown = repr(ch)[1:-1] if ch.isprintable() else f"U+{ord(ch):04X}"
        return Diagnostic("E0002", f"unexpected character `{shown}`", exc.line, exc.column,
                          exc.line, exc.column + 1, file=filename,
                          help=("expected " + _or(allowed)) if allowed else None)
    assert isinstance(exc, UnexpectedToken)
    tok: Token = exc.token
    expected = set(exc.expected or ())
    if tok.type == "$END":
        blocks = _open_blocks(text, len(text))
        line, col = _line_col(text, len(text))
        if blocks:
            label, offset = blocks[-1]
            bl, bc = _line_col(text, offset)
            return Diagnostic("E0003", f"unclosed block: the {label} opened at {bl}:{bc} is never "
                              "closed", bl, bc, bl, bc + 1, file=filename,
                              help="add `}` to close it", notes=(f"the file ends at {line}:{col}",))
        return Diagnostic("E0001", "the file ends too early; expected " + _or(_expected(expected)),
                          line, col, file=filename)
    line, col = tok.line or 1, tok.column or 1
    end_col = (tok.end_column or col + 1) if tok.end_line == tok.line else col + 1
    prev = _previous_text(text, tok.start_pos or 0)
    if ("KEY" in expected) and prev.endswith(("<-", "->", "|")):
        arrow = "|" if prev.endswith("|") else prev[-2:]
        return Diagnostic("E0004", f"missing key after `{arrow}`", line, col, line, end_col,
                          file=filename, help="write the working-memory key, e.g. "
                          "`in angle <- sense/LElbowRoll` or `out value -> elbow/error`")
    # `in x <-` with the key forgotten: the keyword on the next line was read as the key
    swallowed = _KEYWORD_AS_KEY.search(text, 0, tok.start_pos or 0)
    if swallowed and "KEY" not in expected:
        kl, kc = _line_col(text, swallowed.start(3))
        return Diagnostic("E0004", f"missing key after `{swallowed.group(1)}`", kl, kc, kl,
                          kc + len(swallowed.group(3)), file=filename,
                          help=f"`{swallowed.group(3)}` is a keyword, so it cannot be the key; "
                          "write the working-memory key, e.g. `in angle <- sense/LElbowRoll`")
    if prev.endswith(",") and str(tok) in ("]", ")", "}"):
        cl, cc = _line_col(text, text.rfind(",", 0, tok.start_pos or 0))
        return Diagnostic("E0005", f"trailing comma before `{tok}`", cl, cc, cl, cc + 1,
                          file=filename, help="remove the comma")
    start = tok.start_pos or 0
    if start > 0 and text[start - 1] in _IDENT_CHARS and str(tok)[:1] in _IDENT_CHARS:
        word_start = start
        while word_start > 0 and text[word_start - 1] in _IDENT_CHARS:
            word_start -= 1
        return _glued_diagnostic(text, start, text[word_start:start], filename)
    words = [_spell(t).strip("`") for t in expected if _spell(t).startswith("`") and
             _spell(t).strip("`").isalpha()]
    words += [w for t, ws in _WORD_TERMINALS.items() if t in expected for w in ws]
    if tok.type in ("NAME", "KEY", "KIND") or str(tok).isidentifier():
        close = difflib.get_close_matches(str(tok), words, n=1, cutoff=0.6)
        if close:
            return Diagnostic("E0006", f"unknown keyword `{tok}`", line, col, line, end_col,
                              file=filename, help=f"did you mean `{close[0]}`?")
    blocks = _open_blocks(text, tok.start_pos or 0)
    notes = (f"inside the {blocks[-1][0]}",) if blocks else ()
    help_ = None
    spelt = set(_expected(expected))
    if tok.type == "COMPARE" and str(tok) == "<" and spelt == {"`->`"}:
        # `out value <- KEY`: an arrow the wrong way round, not a comparison
        help_ = "an output writes to its key with `->`: `out NAME -> KEY` (`<-` is for inputs)"
    elif tok.type == "COMPARE" and "`and`" in spelt:  # right after a complete comparison
        help_ = "comparisons do not chain: write `a < b and b < c`, or add parentheses"
    return Diagnostic("E0001", f"unexpected {_token_words(tok)}; expected " +
                      _or(_expected(expected)), line, col, line, end_col, file=filename,
                      notes=notes, help=help_)


_KEYWORD_AS_KEY = re.compile(r"(<-|->|\|)((?:\s|#[^\n]*)*)(in|out|reg|when|meta|fitness|atom)"
                             r"[ \t]*\Z")

#: terminals that stand for several keywords
_WORD_TERMINALS = {"KIND": ("actor", "game"), "GOAL": ("max", "min")}


def _glued_diagnostic(text: str, rest_start: int, keyword: str, filename: str) -> Diagnostic:
    """E0006 for a word that begins with a keyword but goes on (``atomx``, ``maximum``)."""
    start = rest_start - len(keyword)
    end = rest_start
    while end < len(text) and text[end] in _IDENT_CHARS:
        end += 1
    word = text[start:end]
    line, col = _line_col(text, start)
    return Diagnostic("E0006", f"unknown keyword `{word[:40]}`", line, col, line,
                      col + len(word), file=filename,
                      help=f"did you mean `{keyword}`? (a space must follow a keyword)")


def _or(words: list[str]) -> str:
    if not words:
        return "nothing more"
    if len(words) == 1:
        return words[0]
    if len(words) > 8:
        words = words[:8] + ["..."]
    return ", ".join(words[:-1]) + " or " + words[-1]


# ---------------------------------------------------------------- building the tree

class _BuildProblem(Exception):
    def __init__(self, diagnostic: Diagnostic) -> None:
        self.diagnostic = diagnostic


def _span(meta: Any) -> n.Span | None:
    if getattr(meta, "empty", True):
        return None
    return n.Span(meta.line, meta.column, meta.end_line, meta.end_column)


def _tspan(tok: Token) -> n.Span:
    return n.Span(tok.line, tok.column, tok.end_line, tok.end_column)


@v_args(meta=True)
class _Builder(Transformer):
    """Lark parse tree -> typed syntax tree, with spans."""

    def __init__(self, filename: str) -> None:
        super().__init__()
        self.filename = filename

    def _number(self, tok: Token, negate: bool = False) -> int | float:
        s = str(tok)
        try:
            value: int | float = int(s) if re.fullmatch(r"[+-]?[0-9]+", s) else float(s)
        except ValueError:  # pragma: no cover - the lexer admits only numbers
            value = math.inf
        if negate:
            value = -value
        if (isinstance(value, float) and not math.isfinite(value)) or \
                (isinstance(value, int) and abs(value) > MAX_INT):
            raise _BuildProblem(Diagnostic(
                "E0012", f"number `{s}` is out of range", tok.line, tok.column, tok.end_line,
                tok.end_column, file=self.filename,
                help=f"numbers must be finite; whole numbers at most {MAX_INT:.0e}"))
        return value

    # structure
    def start(self, meta, items):
        version = n.LANGUAGE_VERSION
        if items and isinstance(items[0], tuple) and items[0][0] == "header":
            version = items[0][1]
            items = items[1:]
        return n.Module(tuple(items), version, span=_span(meta))

    def header(self, meta, items):
        return ("header", int(self._number(items[0])))

    def molecule(self, meta, items):
        kind, name, *rest = items
        tags = tuple(str(x) for x in rest if isinstance(x, str))
        atoms = tuple(x for x in rest if isinstance(x, n.Atom))
        fits = [x for x in rest if isinstance(x, n.Fitness)]
        metas = [x for x in rest if isinstance(x, tuple) and x and x[0] == "meta"]
        meta_entries = tuple(e for m in metas for e in m[1])
        if len(fits) > 1:
            self._duplicate(fits[1].span, "a second `fitness` line", "a game has one fitness output")
        return n.Molecule(str(kind), str(name), atoms, tags, fits[0] if fits else None,
                          meta_entries, span=_span(meta))

    def _duplicate(self, span: n.Span | None, what: str, why: str) -> None:
        line, col = (span.line, span.col) if span else (1, 1)
        raise _BuildProblem(Diagnostic("E0120", f"{what} in one block", line, col,
                                       file=self.filename, help=why))

    def tag(self, meta, items):
        return str(items[0])

    def meta(self, meta, items):
        return ("meta", tuple(items))

    def meta_entry(self, meta, items):
        return n.MetaEntry(str(items[0]), items[1], span=_span(meta))

    def fitness(self, meta, items):
        return n.Fitness(str(items[0]), str(items[1]), span=_span(meta))

    def atom(self, meta, items):
        name, transfer, *body = items
        ins = tuple(x for x in body if isinstance(x, n.Input))
        outs = tuple(x for x in body if isinstance(x, n.Output))
        regs = tuple(x for x in body if isinstance(x, n.Register))
        conds = [x for x in body if isinstance(x, tuple) and x[0] == "when"]
        metas = tuple(e for x in body if isinstance(x, tuple) and x[0] == "meta" for e in x[1])
        if len(conds) > 1:
            self._duplicate(conds[1][1].span, "a second `when` condition",
                            "join the conditions with `and`")
        return n.Atom(str(name), transfer, ins, outs, regs, conds[0][1] if conds else None,
                      metas, span=_span(meta))

    def typed_transfer(self, meta, items):
        name, *params = items
        return n.TypedTransfer(str(name), tuple(p for p in params if p is not None),
                               span=_span(meta))

    def expr_transfer(self, meta, items):
        return n.ExprTransfer(items[0], span=_span(meta))

    def param(self, meta, items):
        return n.Param(str(items[0]), items[1], span=_span(meta))

    def input(self, meta, items):
        return n.Input(str(items[0]), tuple(items[1:]), span=_span(meta))

    def source(self, meta, items):
        key, strength = items[0], items[1] if len(items) > 1 else None
        return n.Source(str(key), None if strength is None else float(strength.value),
                        span=_span(meta))

    def output(self, meta, items):
        return n.Output(str(items[0]), str(items[1]), span=_span(meta))

    def register(self, meta, items):
        return n.Register(str(items[0]), items[1], span=_span(meta))

    def condition(self, meta, items):
        return ("when", items[0])

    # literals
    def signed_number(self, meta, items):
        return n.Number(self._number(items[0]), span=_span(meta))

    def string(self, meta, items):
        raw = str(items[0])[1:-1]
        value = re.sub(r'\\(["\\nt])', lambda m: {"n": "\n", "t": "\t"}.get(m.group(1), m.group(1)),
                       raw)
        return n.String(value, span=_span(meta))

    def true(self, meta, items):
        return n.Bool(True, span=_span(meta))

    def false(self, meta, items):
        return n.Bool(False, span=_span(meta))

    def symbol(self, meta, items):
        return n.Symbol(str(items[0]), span=_span(meta))

    def list(self, meta, items):
        return n.ListLit(tuple(x for x in items if x is not None), span=_span(meta))

    def map(self, meta, items):
        return n.MapLit(tuple(x for x in items if x is not None), span=_span(meta))

    def map_entry(self, meta, items):
        return (str(items[0]), items[1])

    # expressions
    def number(self, meta, items):
        return n.Num(float(self._number(items[0])), span=_span(meta))

    def var(self, meta, items):
        return n.Var(str(items[0]), span=_span(meta))

    def call(self, meta, items):
        name, *args = items
        return n.Call(str(name), tuple(a for a in args if a is not None), span=_span(meta))

    def vector(self, meta, items):
        return n.Vector(tuple(a for a in items if a is not None), span=_span(meta))

    def index(self, meta, items):
        return n.Index(items[0], items[1], span=_span(meta))

    def neg(self, meta, items):
        operand = items[0]
        if isinstance(operand, n.Num):  # -2 is the number -2, not an operation on 2
            return n.Num(-operand.value, span=_span(meta))
        return n.Unary("-", operand, span=_span(meta))

    def not_(self, meta, items):
        return n.Unary("not", items[0], span=_span(meta))

    def _chain(self, meta, items, op_of=None):
        left = items[0]
        i = 1
        while i < len(items):
            if op_of is None:
                op, right = str(items[i]), items[i + 1]
                i += 2
            else:
                op, right = op_of, items[i]
                i += 1
            left = n.Binary(op, left, right, span=_merge(left.span, right.span))
        return left

    def or_expr(self, meta, items):
        return self._chain(meta, items, "or")

    def and_expr(self, meta, items):
        return self._chain(meta, items, "and")

    def comparison(self, meta, items):
        return self._chain(meta, items)

    def sum(self, meta, items):
        return self._chain(meta, items)

    def product(self, meta, items):
        return self._chain(meta, items)

    def power(self, meta, items):
        return n.Binary("**", items[0], items[1], span=_span(meta))


def _merge(a: n.Span | None, b: n.Span | None) -> n.Span | None:
    if a is None or b is None:
        return a or b
    return n.Span(a.line, a.col, b.end_line, b.end_col)
