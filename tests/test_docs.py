"""The documentation: every public name of ``gpijax`` and ``cec`` has a docstring and a place in the
API reference, every public module has a page, and every relative link of the Markdown files
resolves inside the repository.

Fast and static (no mkdocs run): ``make docs`` builds the site with ``--strict``,
which also checks the anchors and the cross-references these tests cannot see.

The docstring rule: a class or function documents itself with its own docstring (a dataclass's
generated signature does not count); a constant is documented by a ``#:`` comment on the line(s)
directly above its assignment in the module that defines it, or by a ``:data:`` mention in its
package's docstring.
"""

from __future__ import annotations

import ast
import importlib.util
import inspect
import re
from pathlib import Path

import pytest

import cec
import gpijax

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
API = DOCS / "api"
PACKAGES = (gpijax, cec)

# Public names without a docstring by the rule above, as "package.NAME". The lead fills them in
# (a `#:` comment above the assignment, or a :data: mention in the package docstring) and removes
# each entry; once the set is empty, delete it: the test then fails for any undocumented name.
MISSING_DOCSTRINGS: set[str] = set()

PUBLIC = [(pkg, name) for pkg in PACKAGES for name in pkg.__all__]
IDS = [f"{pkg.__name__}.{name}" for pkg, name in PUBLIC]


def source_of(module: str) -> Path:
    """The source file of ``module``, found without importing it."""
    spec = importlib.util.find_spec(module)
    assert spec is not None and spec.origin, f"no source for {module}"
    return Path(spec.origin)


def assignment_line(path: Path, name: str) -> int | None:
    """The line of the module-level assignment of ``name`` in ``path`` (None if there is none)."""
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        targets = node.targets if isinstance(node, ast.Assign) else []
        if isinstance(node, ast.AnnAssign):
            targets = [node.target]
        if any(isinstance(t, ast.Name) and t.id == name for t in targets):
            return node.lineno
    return None


def definition(package, name: str) -> tuple[str, str]:
    """``(module, attribute)`` where the public ``name`` of ``package`` is defined."""
    obj = getattr(package, name)
    if inspect.isclass(obj) or inspect.isfunction(obj):
        return obj.__module__, obj.__qualname__
    init = Path(package.__file__)
    for node in ast.walk(ast.parse(init.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            for alias in node.names:
                if (alias.asname or alias.name) == name:
                    relative = "." * node.level + (node.module or "")
                    return importlib.util.resolve_name(relative, package.__name__), alias.name
    if assignment_line(init, name) is not None:
        return package.__name__, name
    raise AssertionError(f"{package.__name__}.{name}: cannot find where it is defined")


def has_docstring(package, name: str) -> bool:
    """Whether the public ``name`` of ``package`` is documented by the rule of the module docstring."""
    obj = getattr(package, name)
    if inspect.isclass(obj) or inspect.isfunction(obj):
        doc = obj.__doc__ or ""
        generated = inspect.isclass(obj) and doc.startswith(f"{obj.__name__}(")  # a dataclass's
        return bool(doc.strip()) and not generated
    if re.search(rf":data:`~?(?:{package.__name__}\.)?{re.escape(name)}`", package.__doc__ or ""):
        return True
    module, attr = definition(package, name)
    path = source_of(module)
    line = assignment_line(path, attr)
    assert line is not None, f"{module}.{attr}: no assignment in {path.name}"
    above = path.read_text(encoding="utf-8").splitlines()[line - 2] if line > 1 else ""
    return above.strip().startswith("#:")


def api_text() -> str:
    return "\n".join(p.read_text(encoding="utf-8") for p in sorted(API.glob("*.md")))


def rendered_objects() -> set[str]:
    """The identifiers the API pages render with a mkdocstrings ``::: identifier`` directive."""
    return set(re.findall(r"^::: *([\w.]+)", api_text(), flags=re.M))


def linked_objects() -> set[str]:
    """The identifiers the API pages link to as ``[text][identifier]`` (autorefs)."""
    return set(re.findall(r"\]\[([\w.]+)\]", api_text()))


@pytest.mark.parametrize(("package", "name"), PUBLIC, ids=IDS)
def test_public_name_has_a_docstring(package, name):
    key = f"{package.__name__}.{name}"
    if key in MISSING_DOCSTRINGS:
        assert not has_docstring(package, name), f"{key} is documented now: remove it from MISSING"
    else:
        assert has_docstring(package, name), f"{key} has no docstring (rule: tests/test_docs.py)"


@pytest.mark.parametrize(("package", "name"), PUBLIC, ids=IDS)
def test_public_name_is_in_the_api_reference(package, name):
    module, attr = definition(package, name)
    identifier = f"{module}.{attr}"
    rendered = rendered_objects()
    assert identifier in linked_objects() | rendered, (
        f"{package.__name__}.{name}: docs/api/ neither links [..][{identifier}] nor renders it"
    )
    assert module in rendered or identifier in rendered, (
        f"{package.__name__}.{name}: no docs/api/ page renders ::: {module} (or ::: {identifier})"
    )


def public_modules() -> list[str]:
    """Every module of the packages' source trees, less ``__main__`` and private modules."""
    names = []
    for package in PACKAGES:
        base = Path(package.__file__).parent
        for path in sorted(base.rglob("*.py")):
            parts = list(path.relative_to(base.parent).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            if parts[-1] == "__main__" or any(p.startswith("_") for p in parts):
                continue
            names.append(".".join(parts))
    return names


@pytest.mark.parametrize("module", public_modules())
def test_public_module_has_an_api_page(module):
    assert module in rendered_objects(), f"no docs/api/ page renders ::: {module}"


def markdown_files() -> list[Path]:
    return [
        ROOT / "README.md",
        ROOT / "CHANGELOG.md",
        *sorted(DOCS.glob("*.md")),
        *sorted(API.glob("*.md")),
    ]


LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
SNIPPET = re.compile(r'^--8<-- *"([^"]+)"', flags=re.M)


def relative_links(text: str) -> list[str]:
    """The relative link and image targets of Markdown ``text`` (code spans and blocks left out)."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    return [
        target
        for target in LINK.findall(text)
        if not target.startswith("#") and not re.match(r"[A-Za-z][A-Za-z0-9+.-]*:", target)
    ]


def test_relative_links_are_found():
    assert relative_links("[a](b.md#c) ![i](img/p.png) [u](https://x.org) [s](#t) `[c](d.md)`") == [
        "b.md#c",
        "img/p.png",
    ]


@pytest.mark.parametrize("path", markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve_inside_the_repository(path):
    text = path.read_text(encoding="utf-8")
    targets = [(path.parent, t.split("#", 1)[0]) for t in relative_links(text)]
    targets += [(ROOT, t) for t in SNIPPET.findall(text)]  # pymdownx.snippets, from the root
    for base, target in targets:
        resolved = (base / target).resolve()
        assert resolved.exists(), f"{path.name}: link to {target}, which does not exist"
        assert resolved == ROOT or ROOT in resolved.parents, f"{path.name}: {target} is outside"


def test_readme_is_a_front_page():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 200
    quick = "\n".join(lines).split("## Quick start", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```\n(.*?)```", quick, flags=re.S).group(1)
    assert [line.split("#")[0].strip() for line in block.splitlines()] == ["make demo", "make test"]
    assert "make test" in (ROOT / ".ci" / "run").read_text(encoding="utf-8")
