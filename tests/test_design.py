"""docs/DESIGN.md holds true of the code: the decisions the code cites exist there, and imports run one way
(core <- planners <- builders <- faces), as its table "The packages and what each may import" says."""

import ast
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "DESIGN.md"
FACES = {"facade", "cli", "service", "pool", "plotting", "demo", "paper", "__main__"}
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


def _imports(path: pathlib.Path) -> set[str]:
    """Top-level package-qualified modules imported anywhere in ``path`` (inside functions too)."""
    package = path.parent.name
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                names = [node.module] if node.module else [a.name for a in node.names]
                out |= {f"{package}.{n}" for n in names}
            elif node.module:
                out.add(node.module)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
    return out


def _layer(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] == "pathgraph":
        return "face" if len(parts) > 1 and parts[1] in FACES else "core"
    return {"planners": "planners", "library_builders": "builders"}.get(parts[0])


ALLOWED = {
    "core": {"core"},
    "planners": {"core", "planners"},
    "builders": {"core", "planners", "builders"},
    "face": {"core", "planners", "builders", "face"},
}


@pytest.mark.parametrize(
    "path",
    [p for p in SOURCES if p.parent.name in ("pathgraph", "planners", "library_builders")],
    ids=lambda p: str(p.relative_to(ROOT)),
)
def test_imports_run_one_way(path):
    layer = _layer(f"{path.parent.name}.{path.stem}")
    if path.stem == "__init__" and path.parent.name == "pathgraph":
        layer = "core"  # ... whose lazy `Library` (module __getattr__) is the face's
    for module in _imports(path):
        target = _layer(module)
        if target is None or (path.name == "__init__.py" and module == "pathgraph.facade"):
            continue
        assert target in ALLOWED[layer], f"{path.relative_to(ROOT)} ({layer}) imports {module} ({target})"
    text = path.read_text(encoding="utf-8")
    if layer == "core":
        outside = "ompl|fastapi|uvicorn|prometheus_client|matplotlib|dask|distributed"  # planners' and the extras'
        assert not re.search(rf"^\s*(from|import) ({outside})\b", text, re.M), path.name


def test_the_import_contract_lists_every_core_module():
    """pyproject's import-linter contract (run by .ci/run) names every pathgraph module but the faces."""
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+

    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["importlinter"]
    core = next(c for c in config["contracts"] if c["name"].startswith("the core"))
    listed = {m.removeprefix("pathgraph.") for m in core["source_modules"]}
    modules = {p.stem for p in (ROOT / "pathgraph").glob("*.py")} - {"__init__"}
    assert listed == modules - FACES, (modules - FACES) ^ listed
    assert {m.removeprefix("pathgraph.") for m in core["forbidden_modules"] if m.startswith("pathgraph.")} == FACES
