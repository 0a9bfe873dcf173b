"""No JS file of the dashboard spells a vocabulary the Python side owns: controller names and
labels, run statuses, outflow limits, solvers, formulations, the paper's sweep families and the
events of the shipped networks. The dashboard reads them from ``GET /api/v1/vocabulary`` and the
network's description (js/vocabulary.js); a string literal equal to one of them is a copy that
drifts. The list is built from the owners, the literals ('...', "...", and `...` without
``${}``; the literals inside a template's ``${}`` too) are read by a small tokenizer below.

Names of the API's request fields (``gamma``, ``horizon``) are object keys and properties in the
JS (``{ gamma: ... }``, ``body.gamma``), which are no string literals: the families named after
the parameter they vary are still caught where a list spells them as values."""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

from solver.controllers import CONTROLLERS
from solver.network import available_networks, load_network
from solver.qp import FORMULATIONS, OUTFLOW_LIMIT_LABELS, OUTFLOW_LIMITS, SOLVERS
from solver.studies import ALL_FAMILIES, family
from storage.models import RunStatus

JS = Path(__file__).resolve().parents[2] / "frontend" / "js"

#: A literal that equals a vocabulary value but is none, with the source just before it that
#: says so. Only one: Plotly names the coordinates of the whole plotting area "paper"
#: (``xref: 'paper'``, ``yref = 'paper'``), the word of the formulation and the family.
ALLOWED = {"paper": re.compile(r"\b[xy]ref\s*[:=]\s*$")}


@cache
def vocabulary() -> dict[str, str]:
    """Every value of the vocabularies -> which vocabulary it is of."""
    out: dict[str, str] = {}

    def add(kind: str, *values: str) -> None:
        for v in values:
            out.setdefault(v, kind)

    for name, spec in CONTROLLERS.items():
        add("controller", name, spec.label)
    add("run status", *(s.value for s in RunStatus))
    add("outflow limit", *OUTFLOW_LIMITS, *OUTFLOW_LIMIT_LABELS.values())
    add("solver", *SOLVERS)
    add("formulation", *FORMULATIONS)
    add("family", *ALL_FAMILIES)
    add("family title", *(family(n).title for n in ALL_FAMILIES if n != "paper"))
    for net in available_networks():
        add(f"event of {net}", *load_network(net).events)
    return out


# --- the tokenizer ---------------------------------------------------------------------------

#: after these a "/" starts a regular expression, not a division
REGEX_AFTER_CHARS = set("(,=:[!&|?{};+-*%<>~^")
REGEX_AFTER_WORDS = {"return", "typeof", "case", "do", "else", "in", "of", "new", "delete", "void"}
REGEX_AFTER_WORDS |= {"throw", "yield", "await"}
WORD = re.compile(r"[A-Za-z_$][\w$]*")
NUMBER = re.compile(r"\d[\w.]*")


@dataclass(frozen=True)
class Literal:
    line: int
    text: str
    before: str  # the source line up to the literal's opening quote

    def __str__(self) -> str:
        return f"line {self.line}: {self.text!r}"


def literals(src: str) -> list[Literal]:
    """Every string literal of ``src``: quoted ones, templates without ``${}``, and those inside
    a template's ``${}``. Comments and regular expressions are skipped. Raises SyntaxError on
    what it cannot read (an unclosed string), so the scan never passes by misreading a file."""
    found: list[Literal] = []
    n = len(src)

    def line(pos: int) -> int:
        return src.count("\n", 0, pos) + 1

    def string(i: int) -> int:
        """The literal opening at ``i`` ('...', "..." or `...`); the index after it."""
        quote, j, buf, plain = src[i], i + 1, [], True
        while j < n and src[j] != quote:
            if src[j] == "\\":
                buf.append(src[j : j + 2])
                j += 2
            elif quote == "`" and src.startswith("${", j):
                plain = False  # its text is built: no name, but its ${} may hold literals
                j = scan(j + 2, inside=True)
            elif src[j] == "\n" and quote != "`":
                raise SyntaxError(f"newline in a string at line {line(i)}")
            else:
                buf.append(src[j])
                j += 1
        if j >= n:
            raise SyntaxError(f"unclosed string at line {line(i)}")
        if plain:
            found.append(Literal(line(i), "".join(buf), src[src.rfind("\n", 0, i) + 1 : i]))
        return j + 1

    def regex(i: int) -> int:
        """The regular expression opening at ``i``; the index after its flags."""
        j, klass = i + 1, False
        while j < n and (src[j] != "/" or klass):
            if src[j] == "\n":
                raise SyntaxError(f"newline in a regular expression at line {line(i)}")
            if src[j] == "\\":
                j += 2
                continue
            klass = src[j] == "[" or (klass and src[j] != "]")
            j += 1
        j += 1
        while j < n and src[j].isalpha():
            j += 1
        return j

    def scan(i: int, inside: bool = False) -> int:
        """Code from ``i`` to the end (or, ``inside`` a ``${``, to its closing brace)."""
        depth, prev = 0, ""
        while i < n:
            c = src[i]
            if c.isspace():
                i += 1
            elif src.startswith("//", i):
                j = src.find("\n", i)
                i = n if j < 0 else j
            elif src.startswith("/*", i):
                j = src.find("*/", i + 2)
                i = n if j < 0 else j + 2
            elif c in "'\"`":
                i, prev = string(i), "literal"
            elif c == "/" and (prev in REGEX_AFTER_CHARS or prev in REGEX_AFTER_WORDS or not prev):
                i, prev = regex(i), "literal"
            elif m := WORD.match(src, i):
                i, prev = m.end(), m.group()
            elif m := NUMBER.match(src, i):
                i, prev = m.end(), "number"
            else:
                if c == "{":
                    depth += 1
                elif c == "}":
                    if inside and depth == 0:
                        return i + 1
                    depth -= 1
                i, prev = i + 1, c
        if inside:
            raise SyntaxError("unclosed ${ in a template")
        return i

    scan(0)
    return found


def spelled(src: str, where: str) -> Iterator[str]:
    """The vocabulary values ``src`` spells as string literals, each with where and what."""
    vocab = vocabulary()
    for lit in literals(src):
        kind = vocab.get(lit.text)
        if kind is None:
            continue
        allowed = ALLOWED.get(lit.text)
        if allowed is not None and allowed.search(lit.before):
            continue
        yield f"{where} {lit} is a {kind}"


# --- the tests -------------------------------------------------------------------------------


def js_files() -> list[Path]:
    return sorted(JS.rglob("*.js"))


@pytest.mark.parametrize("path", js_files(), ids=lambda p: str(p.relative_to(JS)))
def test_no_js_file_spells_a_vocabulary(path: Path) -> None:
    found = list(spelled(path.read_text(encoding="utf-8"), str(path.relative_to(JS))))
    assert not found, (
        "read these from js/vocabulary.js (GET /api/v1/vocabulary) or the network's "
        "description instead:\n" + "\n".join(found)
    )


def test_the_scan_covers_the_dashboard() -> None:
    """Every page, chart and module is scanned, and the list holds each vocabulary."""
    names = {str(p.relative_to(JS)) for p in js_files()}
    assert {"api.js", "format.js", "vocabulary.js", "pages/runs.js", "now/plan.js"} <= names
    kinds = set(vocabulary().values())
    assert {"controller", "run status", "outflow limit", "solver", "formulation", "family"} <= kinds
    assert {"event of astlingen", "event of theta"} <= kinds
    assert all(vocabulary()[k] == "controller" for k in ("ccmpc", "CC-MPC"))


def test_the_tokenizer_reads_what_the_dashboard_writes() -> None:
    src = r"""
    // 'ccmpc' in a comment
    /* "queued" in a block */
    const re = /['"]done[`]/g, half = a / b / c;
    const t = `plain ${x === 'mpc' ? `inner ${y}` : "oct2005"} end`;
    const bare = `linear`;
    if (s === 'it\'s') return /\/paper\//.test(u);
    layout = { xref: 'paper', yref: "paper" }; kind = 'paper';
    """
    texts = [lit.text for lit in literals(src)]
    assert texts == ["mpc", "oct2005", "linear", r"it\'s", "paper", "paper", "paper"]
    assert [lit.line for lit in literals(src)] == [5, 5, 6, 7, 8, 8, 8]
    lits = literals(src)
    allowed = [ALLOWED["paper"].search(lit.before) is not None for lit in lits[-3:]]
    assert allowed == [True, True, False]
    with pytest.raises(SyntaxError):
        literals("const s = 'unclosed\n';")


def test_the_scan_finds_a_copy() -> None:
    """What the dashboard used to have: its copies of the statuses, the families, the event."""
    old = (
        "const ACTIVE = new Set(['queued', 'running']);\n"
        "const FAMILIES = [{ value: 'gamma', label: 'gamma: confidence level' }];\n"
        "select({}, events, 'oct2005'); x = { xref: 'paper' }; t = `${n} · CC-MPC`;\n"
        "p.controller === 'ccmpc' ? `γ = ${p.gamma}` : `${'linear'}`;\n"
    )
    found = [f.split(" is a ")[1] for f in spelled(old, "old.js")]
    assert found == [
        "run status",
        "run status",
        "family",
        "event of astlingen",
        "controller",
        "outflow limit",
    ]
