"""Diagnostics: problems in a user's ``.mol`` text, told in the language's own words.

Every diagnostic has a stable code, a position (file:line:col), a message, and optionally a help
line ("did you mean ..."). ``render`` prints it the way compilers do, with the source line and a
caret under the offending text; ``to_json`` is for ``--format json``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Iterable, Sequence

ERROR = "error"
WARNING = "warning"

#: Every code the project emits, with a one-line title (README and ``molc check --explain``).
CODES: dict[str, str] = {
    # reading the file
    "E0001": "unexpected token",
    "E0002": "unexpected character",
    "E0003": "unclosed block at end of file",
    "E0004": "missing key after an arrow",
    "E0005": "trailing comma",
    "E0006": "misspelt keyword",
    "E0007": "file is not valid UTF-8",
    "E0008": "file is binary, not text",
    "E0009": "file too large",
    "E0010": "nesting too deep",
    "E0011": "file holds no molecule",
    "E0012": "number out of range",
    "E0013": "unsupported language version",
    "E0014": "molecule too large",
    # meaning
    "E0101": "unknown atom type",
    "E0102": "unknown parameter",
    "E0103": "missing parameter",
    "E0104": "mistyped parameter",
    "E0105": "parameter out of range",
    "E0106": "duplicate atom name",
    "E0107": "duplicate molecule name",
    "E0108": "read of a key that nothing writes",
    "E0109": "write to a sensor key",
    "E0110": "motor key or joint the body does not have",
    "E0111": "unknown name in an expression",
    "E0112": "wrong number of arguments",
    "E0113": "game without a fitness output",
    "E0114": "invalid competing-source strengths",
    "E0115": "unknown or missing input or output",
    "E0116": "unknown tag",
    "E0117": "invalid metadata",
    "E0118": "atom type not allowed in this kind of molecule",
    "E0119": "unknown or mistyped register",
    "E0120": "duplicate input, output or register",
    "E0121": "fitness in an actor molecule",
    "E0122": "write of a shape the key does not hold",
    "E0123": "input of the wrong shape",
    "E0124": "vector fitness key",
    "E0125": "constant index out of bounds",
    "E0126": "no initiator: no trial can start",
    "E0127": "over the memory budget",
    "E0128": "over the time budget per tick",
    "W0201": "output that nothing reads",
    "W0202": "input the expression never uses",
    "W0203": "key written by several atoms",
    "W0204": "unknown metadata key",
    "W0205": "source listed twice",
    "W0206": "file without games",
}


@dataclass(frozen=True)
class Diagnostic:
    code: str
    message: str
    line: int = 1
    col: int = 1
    end_line: int | None = None
    end_col: int | None = None
    severity: str = ERROR
    help: str | None = None
    file: str = "<string>"
    notes: tuple[str, ...] = field(default=())

    @property
    def is_error(self) -> bool:
        return self.severity == ERROR

    def render(self, source: str | Sequence[str] | None = None) -> str:
        """``file:line:col: error[CODE]: message``, the source line, a caret, and help.

        ``source`` is the text, or its lines as :func:`source_lines` splits them (to render
        many diagnostics of one file without splitting it again for each)."""
        head = f"{self.file}:{self.line}:{self.col}: {self.severity}[{self.code}]: {self.message}"
        out = [head]
        lines = source_lines(source) if isinstance(source, str) else (source or ())
        if 1 <= self.line <= len(lines):
            line = lines[self.line - 1].removesuffix("\r")
            if len(line) > 200:  # keep a window around the caret on very long lines
                start = max(0, self.col - 80)
                line, col = line[start:start + 160], self.col - start
            else:
                col = self.col
            # one visible character for each: a tab, a control byte (E0008) or an escape
            # sequence must neither shift the caret nor reach the terminal
            text = "".join(c if c.isprintable() else " " if c == "\t" else "\ufffd"
                           for c in line)
            width = 1
            if self.end_line == self.line and self.end_col and self.end_col > self.col:
                width = min(self.end_col - self.col, max(1, len(text) - col + 1))
            gutter = f"{self.line:>5} | "
            out.append(gutter + text)
            out.append(" " * (len(gutter) - 2) + "| " + " " * (col - 1) + "^" * width)
        for note in self.notes:
            out.append(f"      = note: {note}")
        if self.help:
            out.append(f"      = help: {self.help}")
        return "\n".join(out)

    def to_json(self) -> dict:
        return asdict(self)


def source_lines(source: str | None) -> list[str]:
    """A text's lines as the lexer counts them: split at \\n only (``splitlines`` would also
    split at \\r, \\x0c, U+2028, ... and shift every line after)."""
    return source.split("\n") if source else []


def render_all(diags: Iterable[Diagnostic], source: str | None = None) -> str:
    """Every diagnostic rendered against one text, which is split once: linear in the text
    and the diagnostics, where rendering each on its own would split the text each time."""
    lines = source_lines(source)
    return "\n".join(d.render(lines) for d in diags)


class MolError(Exception):
    """A user's text could not be read; carries the diagnostics to show. Never an internal bug."""

    def __init__(self, diagnostics: Sequence[Diagnostic], source: str | None = None) -> None:
        self.diagnostics = tuple(diagnostics)
        self.source = source
        super().__init__(f"{len(self.diagnostics)} problem(s)")

    def __str__(self) -> str:  # rendered when asked for, not each time one is raised
        return render_all(self.diagnostics, self.source)

    def __reduce__(self):
        # rebuilt from what it carries, so it crosses a process boundary (a worker of a
        # ProcessPoolExecutor raising it reaches the caller as the same error)
        return (type(self), (self.diagnostics, self.source))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MolError):
            return NotImplemented
        return (self.diagnostics, self.source) == (other.diagnostics, other.source)

    def __hash__(self) -> int:
        return hash((self.diagnostics, self.source))


class InternalError(Exception):
    """A bug in molc itself, as opposed to a problem in the user's input."""


def errors(diags: Iterable[Diagnostic]) -> list[Diagnostic]:
    return [d for d in diags if d.is_error]


def sort_key(d: Diagnostic) -> tuple:
    return (d.file, d.line, d.col, d.code)
