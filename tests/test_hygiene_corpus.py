"""The CI-sized bad-input corpus over every verb (benchmarks/hygiene_corpus.py --size ci; issue 15).

The corpus builds small valid inputs, then runs every verb of ``sightline --help`` in-process on
missing / empty / corrupt / wrong-schema / wrong-type files, NaN / Inf / negative / huge option
values, outputs that resolve to an input or cannot be written, degenerate data, and good runs
(umask 022, SOURCE_DATE_EPOCH: modes 0644 and identical bytes on a rerun). Every case must keep
the contract; the full corpus is ``python benchmarks/hygiene_corpus.py`` (docs/hygiene.md).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def corpus():
    spec = importlib.util.spec_from_file_location("hygiene_corpus", ROOT / "benchmarks" / "hygiene_corpus.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["hygiene_corpus"] = mod              # its dataclass needs its module registered
    spec.loader.exec_module(mod)
    return mod


def test_every_verb_has_a_corpus_entry(corpus):
    from sightline.cli import VERB_MODULES

    leaves = dict(corpus._leaf_commands())
    assert set(leaves) == set(corpus.VERBS)
    assert sum(len(m.COMMANDS) for m in VERB_MODULES) >= len(VERB_MODULES)


def test_ci_corpus_is_clean(corpus, tmp_path):
    lines = []
    cases, failures = corpus.run_corpus("ci", work=tmp_path, log=lines.append)
    verbs = {c.verb for c in cases}
    kinds = {c.kind.split(":")[0] for c in cases}
    assert len(verbs) == len(corpus.VERBS) and len(cases) > 300
    assert {"option", "output", "degenerate", "good", "camera", "image", "observations", "rig"} <= kinds
    assert not failures, "\n".join(lines)


def test_the_checks_can_fail(corpus):
    """The contract check flags exit 0, a changed input, a new output, a traceback, two error lines, no name."""
    c = corpus.Case("x", "file:y", [], "bad", ("in.json",))
    before = {"in.json": ("file", "h", 1, 0o644)}
    assert corpus._check_bad(c, 2, "error: in.json: bad\n", before, before, False) == []
    assert any("exit 0" in p for p in corpus._check_bad(c, 0, "", before, before, False))
    after = {"in.json": ("file", "h2", 2, 0o644), "o.json": ("file", "z", 3, 0o644)}
    p = corpus._check_bad(c, 2, "error: in.json: bad\n", before, after, False)
    assert any("changed" in x for x in p) and any("output written" in x for x in p)
    p = corpus._check_bad(c, 2, "Traceback (most recent call last):\nerror: a\nerror: b in.json\n", before, before,
                          False)
    assert any("traceback" in x for x in p) and any("2 error lines" in x for x in p)
    assert any("names none" in x for x in corpus._check_bad(c, 2, "error: other\n", before, before, False))
    assert any("leaked" in x for x in corpus._check_bad(c, 2, "libpng error: x\nerror: in.json\n", before, before,
                                                         False))
