"""docs/DESIGN.md holds true of the code: the decisions the code cites exist there, and imports run down
its layers (foundations <- geometry <- phase <- library <- plans <- planners <- builders <- faces), as its table
"The layers and what each may import" says."""

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "DESIGN.md"
SOURCES = sorted(
    p
    for folder in ("pathgraph", "planners", "library_builders", "tests", "benchmarks", "examples")
    for p in (ROOT / folder).rglob("*.py")
)


def _decisions() -> set[int]:
    text = DESIGN.read_text(encoding="utf-8")
    section = text.split("## Decisions", 1)[1].split("\n## ", 1)[0]
    return {int(n) for n in re.findall(r"^(\d+)\. \*\*", section, re.M)}


def test_design_notes_are_in_the_repository_and_numbered():
    assert DESIGN.is_file()
    assert _decisions() >= set(range(1, 8))  # the seven decisions the code has always cited


@pytest.mark.parametrize(
    "path",
    [ROOT / "README.md"] + [p for p in SOURCES if p.name != "test_design.py"],
    ids=lambda p: str(p.relative_to(ROOT)),
)
def test_references_to_the_design_notes_point_to_docs_design(path):
    text = path.read_text(encoding="utf-8")
    decisions = _decisions()
    for match in re.finditer(r"DESIGN", text):
        line = text[text.rfind("\n", 0, match.start()) + 1 : text.find("\n", match.start())]
        assert text[match.start() - 5 : match.start() + 9] == "docs/DESIGN.md", f"{path.name}: {line.strip()}"
    for n in re.findall(r"DESIGN\.md(?:\)|\]\([^)]*\))?,? decisions? (\d+)", text):
        assert int(n) in decisions, f"{path.name} cites decision {n}, which docs/DESIGN.md does not have"


def test_the_import_contracts_hold():
    """pyproject's import-linter contracts (the layers of docs/DESIGN.md; .ci/run runs them too), imports
    inside functions included."""
    cli = pytest.importorskip("importlinter.cli")

    assert cli.lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True, no_logo=True) == 0


def test_every_pathgraph_module_is_in_a_layer():
    """A new module directly under pathgraph/ is a foundation named in the layers contract, or it goes in a
    subpackage (docs/DESIGN.md, "Where a new thing goes")."""
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+

    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["importlinter"]
    layers = next(c for c in config["contracts"] if c["type"] == "layers")["layers"]
    named = {m.strip() for layer in layers for m in re.split(r"[|:]", layer)}
    packages = {f"pathgraph.{p.parent.name}" for p in (ROOT / "pathgraph").glob("*/__init__.py")}
    modules = {f"pathgraph.{p.stem}" for p in (ROOT / "pathgraph").glob("*.py")} - {"pathgraph.__init__"}
    assert packages <= named, packages - named
    assert modules - named == {"pathgraph.__main__"}, modules - named
