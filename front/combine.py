"""Several ``.mol`` files checked and run as one program (``molc run actors.mol games.mol``).

Keys are one global namespace, so a game in one file may read what an actor in another
writes: the files are checked together, as one module. Each file is parsed on its own (a
syntax error names its own file); the parsed modules are joined with every line of file k
shifted past the files before it, the joined module is checked once, and every diagnostic is
moved back to its own file, line and column. Molecule names must differ across the files: a
clash is E0107, naming where the other definition is.
"""
from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import Any, Sequence

from molc.dsl import nodes
from molc.dsl.budget import Budget
from molc.dsl.diagnostics import Diagnostic, MolError, sort_key
from molc.dsl.parser import decode, parse


@dataclass(frozen=True)
class Combined:
    """The files read together: their names and texts (None where not text), the joined module
    (None when a file did not parse), every diagnostic in its own file's coordinates, and the
    first line of each file in the joined module (``locate`` maps a joined line back)."""

    files: tuple[str, ...]
    texts: tuple[str | None, ...]
    module: nodes.Module | None
    diagnostics: tuple[Diagnostic, ...]
    offsets: tuple[int, ...]

    @property
    def errors(self) -> tuple[Diagnostic, ...]:
        return tuple(d for d in self.diagnostics if d.is_error)

    @property
    def ok(self) -> bool:
        return self.module is not None and not self.errors

    def locate(self, line: int | None) -> tuple[str, int | None]:
        """The file and the line in it of ``line`` of the joined module."""
        if line is None:
            return self.files[0], None
        k = max((i for i, off in enumerate(self.offsets) if off < line), default=0)
        return self.files[k], line - self.offsets[k]

    def by_file(self) -> list[tuple[str, list[Diagnostic], str | None]]:
        """Each file with its diagnostics (sorted) and its text, in the order given."""
        return [(f, sorted((d for d in self.diagnostics if d.file == f), key=sort_key), t)
                for f, t in zip(self.files, self.texts)]


def load_files(sources: Sequence[tuple[str, bytes | str]], registry: Any, body: Any,
               budget: Budget | None = None) -> Combined:
    """Parse each ``(filename, bytes or text)``, then check them together (module doc); never
    raises for a problem in the input. One file is checked exactly as ``molc check`` does."""
    from molc.api import check
    files = tuple(name for name, _ in sources)
    texts: list[str | None] = []
    modules: list[nodes.Module | None] = []
    diags: list[Diagnostic] = []
    for name, data in sources:
        try:
            text = decode(data, name)
        except MolError as exc:
            texts.append(exc.source)
            modules.append(None)
            diags.extend(exc.diagnostics)
            continue
        texts.append(text)
        try:
            modules.append(parse(text, name))
        except MolError as exc:
            modules.append(None)
            diags.extend(exc.diagnostics)
    if diags or not modules:  # a file that does not parse: nothing is checked further
        return Combined(files, tuple(texts), None, tuple(diags), (0,) * len(files))
    if len(modules) == 1:
        module = modules[0]
        assert module is not None
        found = check(module, registry, body, files[0], budget)
        return Combined(files, tuple(texts), module, tuple(found), (0,))
    offsets, line = [], 0
    joined: list[nodes.Molecule] = []
    for text, module in zip(texts, modules):
        assert module is not None and text is not None
        offsets.append(line)
        joined.extend(_shifted(m, line) for m in module.molecules)
        line += text.count("\n") + 1
    first = modules[0]
    assert first is not None
    module = nodes.Module(molecules=tuple(joined), version=first.version)
    out = Combined(files, tuple(texts), module, (), tuple(offsets))
    found = [_moved(d, out) for d in check(module, registry, body, "<joined>", budget)]
    found = [_clash(d, out) if d.code == "E0107" else d for d in found]
    found = [_local_notes(d, out) for d in found]
    return dataclasses.replace(out, diagnostics=tuple(sorted(found, key=lambda d: (
        files.index(d.file) if d.file in files else 0, d.line, d.col, d.code))))


def _shifted(node: Any, lines: int) -> Any:
    """``node`` with every span ``lines`` lines further down (the node itself when 0)."""
    if lines == 0:
        return node
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(node):
        value = getattr(node, f.name)
        new = _shift_value(value, lines)
        if new is not value:
            changes[f.name] = new
    span = node.span
    if span is not None:
        changes["span"] = nodes.Span(span.line + lines, span.col, span.end_line + lines,
                                     span.end_col)
    return dataclasses.replace(node, **changes) if changes else node


def _shift_value(value: Any, lines: int) -> Any:
    if isinstance(value, nodes.Node):
        return _shifted(value, lines)
    if isinstance(value, tuple):
        items = tuple(_shift_value(x, lines) for x in value)
        return items if any(a is not b for a, b in zip(items, value)) else value
    return value


def _moved(d: Diagnostic, combined: Combined) -> Diagnostic:
    """A diagnostic of the joined module in its own file's coordinates."""
    file, line = combined.locate(d.line)
    end = None if d.end_line is None else d.end_line - (d.line - (line or d.line))
    return dataclasses.replace(d, file=file, line=line or 1, end_line=end)


_FIRST_AT = re.compile(r"first defined at (\d+):(\d+)")


def _local_notes(d: Diagnostic, combined: Combined) -> Diagnostic:
    """Notes that name a line ("first defined at L:C") in the file's own coordinates."""
    def local(m: re.Match) -> str:
        file, line = combined.locate(int(m.group(1)))
        where = f"{line}:{m.group(2)}" if file == d.file else f"{file}:{line}:{m.group(2)}"
        return f"first defined at {where}"
    notes = tuple(_FIRST_AT.sub(local, n) for n in d.notes)
    return d if notes == d.notes else dataclasses.replace(d, notes=notes)


_TWICE = re.compile(r"molecule `([^`]+)` is defined twice")


def _clash(d: Diagnostic, combined: Combined) -> Diagnostic:
    """E0107 for a molecule defined in two of the files: say where the other one is."""
    m = _TWICE.match(d.message)
    if m is None or combined.module is None:
        return d
    name = m.group(1)
    first = next((mol for mol in combined.module.molecules if mol.name == name), None)
    if first is None or first.span is None:
        return d
    file, line = combined.locate(first.span.line)
    if file == d.file:
        return d
    return dataclasses.replace(
        d, message=f"molecule `{name}` is also defined in {file}:{line}:{first.span.col}; the "
        "molecules of files run together must have different names",
        notes=(), help="rename one of the two (the names of the keys it writes need not change)")
