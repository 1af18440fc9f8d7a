"""Rules of the source tree itself: no file in src/ over 450 lines, no private name imported across modules.

A file over the limit is split by job (docs/architecture.md says which module holds what); a name
another module needs is public (no leading underscore), so what a module may change freely stays
visible at a glance.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 450


def _sources() -> list[Path]:
    return sorted(p for p in (ROOT / "src").rglob("*.py") if "__pycache__" not in p.parts)


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def test_no_source_file_is_over_450_lines():
    sources = _sources()
    assert len(sources) > 50, "src/ not found"
    long = {str(p.relative_to(ROOT)): n for p in sources if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}, f"over {MAX_LINES} lines (split by job): {long}"


def test_no_private_name_is_imported_across_modules():
    found = []
    for path in _sources():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                module = node.module or ""
                names = [a.name for a in node.names if _private(a.name)]
                if names or any(_private(part) for part in module.split(".")):
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}: from {'.' * node.level}{module} "
                                 f"import {', '.join(names) or '...'}")
            elif isinstance(node, ast.Import):
                found += [f"{path.relative_to(ROOT)}:{node.lineno}: import {a.name}" for a in node.names
                          if any(_private(part) for part in a.name.split("."))]
    assert found == [], "private names imported (make them public, or keep them in their module):\n" + "\n".join(found)
