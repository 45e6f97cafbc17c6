"""The package uses no private internals of its libraries and no tricks that make a change expensive:
no ``object.__new__`` or ``__dict__`` filling of dataclasses, no ``exec``, nothing private of numba
(``_CacheLocator``, dispatcher entry points, the ``_nrt`` option) or of ``queue``/``threading``
(``.mutex``, ``._waiters``). Read from the source, so a new use is named with its file and line."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "motionbridge"
PATTERNS = {
    "object.__new__": re.compile(r"object\.__new__"),
    "__dict__ filling": re.compile(r"\.__dict__(\.update|\[)"),
    "exec": re.compile(r"(?<![\w.])exec\("),
    "numba's private cache locator": re.compile(r"_CacheLocator|_locator_classes|_hash_source_file"),
    "a dispatcher's entry point": re.compile(r"\.overloads\[|entry_point\b"),
    "numba's private _nrt option": re.compile(r"[\"']_nrt[\"']"),
    "queue/threading internals": re.compile(r"\.(mutex|not_empty|not_full|_waiters|unfinished_tasks)\b"),
}


FILES = sorted(ROOT.rglob("*.py"))


@pytest.mark.parametrize("name", sorted(PATTERNS))
def test_the_package_uses_no(name):
    assert len(FILES) > 50, f"found only {len(FILES)} source files under {ROOT}"
    pat = PATTERNS[name]
    hits = [f"{p.relative_to(ROOT.parent)}:{i}: {line.strip()}"
            for p in FILES for i, line in enumerate(p.read_text().splitlines(), 1)
            if pat.search(line) and not line.lstrip().startswith("#")]
    assert not hits, "\n".join(hits)
