"""A pre-scan of TOML text that bounds what parsing it would cost, before it is parsed.

Python's TOML parser (:mod:`tomllib`) recurses once for each level of arrays and inline
tables (an array 500 deep raises ``RecursionError``), and its time and memory grow
with the square of the parts of a dotted key (one key of 20,000 parts, 40 KB of text,
took 16 s and 2.4 GB). :func:`scan` reads the text once, the way :mod:`tomllib` reads
it (strings, comments, keys, values; ``\\r\\n`` as ``\\n``), and raises
:class:`TooComplex` at the first place where arrays and inline tables nest deeper, or
a dotted key or table header has more parts, than the limits it is given. It checks
nothing else: text it lets through may still be invalid TOML, which :mod:`tomllib`
then reports (the scan stops where the text stops making sense, and so does the
parser, so nothing beyond that point is ever parsed).

This module imports nothing else of the package.
"""

from __future__ import annotations

import re


class TooComplex(ValueError):
    """TOML text beyond a limit of :func:`scan`: at which line, and what."""

    def __init__(self, line: int, problem: str):
        self.line, self.problem = line, problem
        super().__init__(f"line {line}: {problem}")

    def __reduce__(self):  # pickled as its own arguments (a worker's error reaches the parent as itself)
        return (type(self), (self.line, self.problem))


_WS = re.compile(r"[ \t]*")
_WS_NEWLINES_COMMENTS = re.compile(r"(?:[ \t\n]|#[^\n]*)*")
_BARE = re.compile(r"[A-Za-z0-9_-]+")
_SCALAR = re.compile(r"[^,\[\]{}#\"'\n]+")
"""A number, a date or time (which may hold a space), a boolean, inf or nan: the
values that are neither strings nor arrays nor tables hold none of these characters."""
_BASIC_STOP = re.compile(r'["\\\n]')
_MULTILINE_STOP = re.compile(r'["\\]')


def scan(text: str, *, max_depth: int, max_key_parts: int) -> None:
    """Raise :class:`TooComplex` if arrays and inline tables in ``text`` nest deeper
    than ``max_depth`` at any point, or a key or table header has more than
    ``max_key_parts`` dotted parts. Time linear in the length of ``text``."""
    text = text.replace("\r\n", "\n")
    n = len(text)
    pos = 0
    stack: list[str] = []
    """The arrays (``[``) and inline tables (``{``) open at ``pos``, innermost last."""
    expect = "statement"
    """What comes next: a ``statement`` (a line at the top level: a key = value, a table
    header, a comment), a ``key`` (in an inline table), a ``value``, or what may follow
    a value or a header (``after``)."""

    def fail(problem: str) -> TooComplex:
        return TooComplex(text.count("\n", 0, pos) + 1, problem)

    def key(at: int) -> int:
        """Skip the key at ``at`` (and the blanks after it); -1 if it is not one."""
        parts = 0
        while True:
            at = _skip(_WS, text, at)
            if at < n and text[at] == '"':
                at = _basic(text, at)
            elif at < n and text[at] == "'":
                at = _literal(text, at)
            else:
                bare = _BARE.match(text, at)
                at = bare.end() if bare else -1
            if at < 0:
                return -1
            parts += 1
            if parts > max_key_parts:
                raise fail(f"a key of more than {max_key_parts} dotted parts (the limit)")
            at = _skip(_WS, text, at)
            if at >= n or text[at] != ".":
                return at
            at += 1

    def opened(bracket: str) -> None:
        stack.append(bracket)
        if len(stack) > max_depth:
            raise fail(f"arrays and inline tables nested more than {max_depth} deep (the limit)")

    while pos < n:
        if expect == "statement":
            pos = _skip(_WS_NEWLINES_COMMENTS, text, pos)
            if pos >= n:
                return
            if text[pos] == "[":  # a table header, [name] or [[name]]
                double = text.startswith("[[", pos)
                pos = key(pos + (2 if double else 1))
                close = "]]" if double else "]"
                if pos < 0 or not text.startswith(close, pos):
                    return  # not TOML: the parser says so, and reads no further
                pos += len(close)
                expect = "after"
                continue
            pos = key(pos)
            if pos < 0 or not text.startswith("=", pos):
                return
            pos += 1
            expect = "value"
        elif expect == "key":  # in an inline table
            pos = _skip(_WS, text, pos)
            if text.startswith("}", pos):  # an empty table
                stack.pop()
                pos += 1
                expect = "after"
                continue
            pos = key(pos)
            if pos < 0 or not text.startswith("=", pos):
                return
            pos += 1
            expect = "value"
        elif expect == "value":
            in_array = bool(stack) and stack[-1] == "["
            pos = _skip(_WS_NEWLINES_COMMENTS if in_array else _WS, text, pos)
            if pos >= n:
                return
            c = text[pos]
            if c == "[":
                opened("[")
                pos += 1
                continue
            if c == "{":
                opened("{")
                pos += 1
                expect = "key"
                continue
            if c == "]" and in_array:  # an empty array, or a comma before the end
                stack.pop()
                pos += 1
                expect = "after"
                continue
            if c == '"':
                pos = _multiline_basic(text, pos) if text.startswith('"""', pos) else _basic(text, pos)
            elif c == "'":
                pos = _multiline_literal(text, pos) if text.startswith("'''", pos) else _literal(text, pos)
            else:
                scalar = _SCALAR.match(text, pos)
                pos = scalar.end() if scalar else -1
            if pos < 0:
                return
            expect = "after"
        else:  # after a value or a header
            if not stack:
                pos = _skip(_WS, text, pos)
                if pos < n and text[pos] == "#":
                    end = text.find("\n", pos)
                    pos = n if end < 0 else end
                if pos < n and text[pos] != "\n":
                    return
                expect = "statement"
                continue
            in_array = stack[-1] == "["
            pos = _skip(_WS_NEWLINES_COMMENTS if in_array else _WS, text, pos)
            if pos >= n:
                return
            c = text[pos]
            if c == ",":
                pos += 1
                expect = "value" if in_array else "key"
            elif c == ("]" if in_array else "}"):
                stack.pop()
                pos += 1
            else:
                return


def _skip(blanks: re.Pattern[str], text: str, at: int) -> int:
    """Past the run of ``blanks`` (which may be empty) at ``at``."""
    run = blanks.match(text, at)
    return run.end() if run else at


def _basic(text: str, at: int) -> int:
    """The end of the one-line basic string ``"..."`` at ``at``; -1 if it has none."""
    at += 1
    while True:
        stop = _BASIC_STOP.search(text, at)
        if stop is None or stop.group() == "\n":
            return -1
        if stop.group() == "\\":
            at = stop.end() + 1  # an escape: the next character is not the end
            continue
        return stop.end()


def _literal(text: str, at: int) -> int:
    """The end of the one-line literal string ``'...'`` at ``at``; -1 if it has none."""
    end = text.find("'", at + 1)
    newline = text.find("\n", at + 1, end if end >= 0 else len(text))
    return -1 if end < 0 or newline >= 0 else end + 1


def _multiline_basic(text: str, at: int) -> int:
    """The end of the multi-line basic string ``\"\"\"...\"\"\"`` at ``at``; -1 if none."""
    at += 3
    while True:
        stop = _MULTILINE_STOP.search(text, at)
        if stop is None:
            return -1
        if stop.group() == "\\":
            at = stop.end() + 1
        elif text.startswith('"""', stop.start()):
            return _extra_quotes(text, stop.start() + 3, '"')
        else:
            at = stop.end()


def _multiline_literal(text: str, at: int) -> int:
    """The end of the multi-line literal string ``'''...'''`` at ``at``; -1 if none."""
    end = text.find("'''", at + 3)
    return -1 if end < 0 else _extra_quotes(text, end + 3, "'")


def _extra_quotes(text: str, at: int, quote: str) -> int:
    """Past the up to two quotes a multi-line string may end with before its closing
    three (``\"\"\"a\"\"\"\"`` holds ``a"``), as :mod:`tomllib` reads them."""
    for _ in range(2):
        if text.startswith(quote, at):
            at += 1
    return at
