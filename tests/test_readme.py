"""The README's sample outputs are what its commands print now.

Runs the README's own commands (read from the README, output paths moved to a temporary folder) through
``pathgraph.faces.cli.main``: the library build of "Primitive libraries" (2,000 primitives, the default seed: about
20 s), ``pathgraph info`` on it and the ``pathgraph plan`` of "Planning queries". Deterministic values are
compared exactly (counts, digest, identity, limits, durations, points); the few that are not (the planning
time, the index's bytes per primitive, which depends on zlib) by their format. Edit a command or its output
in the README, or the output of a command, without the other, and this fails.
"""

import json
import pathlib
import re
import shlex

import pytest

from pathgraph.faces.cli import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
NUMBER = r"\d+(?:\.\d+)?"

#: The versions the README's samples were printed with: what a library build's numbers (sampling, dynamics,
#: meshes, compiled kernels) depend on. With these installed, samples are compared exactly; with others a
#: build may round differently, so digests, identities, counts and durations are compared by their form
#: (the text around them exact). That one environment gives one digest, whatever else differs, is
#: tests/test_library.py's (a rebuild, two workers and a Dask cluster give the same digest).
SAMPLE_VERSIONS = {
    "numpy": "2.4.6",
    "scipy": "1.17.1",
    "pin": "4.1.0",
    "coal": "3.0.3",
    "eigenpy": "3.13.0",
    "ompl": "2.0.1",
    "example-robot-data": "5.0.0",
    "numba": "0.68.1",
    "cmeel-assimp": "6.0.5",
}


def _installed(dist: str) -> str | None:
    from importlib import metadata

    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


SAME_VERSIONS = all(_installed(d) == v for d, v in SAMPLE_VERSIONS.items())


def _form(text: str) -> str:
    """``text`` with its hex digests and numbers replaced by placeholders: how a sample reads on any versions."""
    return re.sub(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", "<n>", re.sub(r"\b[0-9a-f]{8,}\b", "<hex>", text))


def _agrees(printed: str, said: str) -> bool:
    """A printed line against the README's: equal with the sample's versions installed, of one form otherwise."""
    return printed == said if SAME_VERSIONS else _form(printed) == _form(said)


def test_the_form_of_a_line_keeps_its_words():
    """Compared by form, other digests and counts agree; other words do not."""
    line = "  switches   5058 at speed, 8875 stop-only; digest a1e2977fb81f4cf9, 2.0617 s"
    assert _form(line) == _form("  switches   5061 at speed, 8870 stop-only; digest 0b3c44de19aa02f7, 2.1 s")
    assert _form(line) != _form("  switches   5058 at rest, 8875 stop-only; digest a1e2977fb81f4cf9, 2.0617 s")


def test_the_sample_versions_are_dependencies():
    """Every distribution the samples' versions name is installed with the project (else the exact check could
    never run)."""
    missing = [d for d in SAMPLE_VERSIONS if _installed(d) is None]
    assert not missing, missing


def _blocks() -> list[tuple[str, str]]:
    """The README's fenced code blocks as (language, text)."""
    return [(m.group(1), m.group(2)) for m in re.finditer(r"^```(\w*)\n(.*?)^```", README, re.M | re.S)]


def _block_after(predicate) -> tuple[str, str]:
    """The block containing a command (``predicate`` true of its text) and the output block after it."""
    blocks = _blocks()
    for k, (lang, text) in enumerate(blocks[:-1]):
        if lang == "bash" and predicate(text):
            return text, blocks[k + 1][1]
    raise AssertionError("README: command block not found")


def _commands(text: str) -> list[list[str]]:
    """``pathgraph ...`` command lines of a bash block (continuations joined, comments dropped)."""
    joined = re.sub(r"\\\n\s*", " ", text)
    return [
        shlex.split(line.split("#", 1)[0])[1:] for line in joined.splitlines() if line.strip().startswith("pathgraph ")
    ]


def _keys(text: str, depth: int) -> set[str]:
    """The keys at nesting ``depth`` of a JSON-like sample (one with ``...`` elisions)."""
    keys, level = set(), 0
    for m in re.finditer(r'[{}\[\]]|"(\w+)":', text):
        token = m.group(0)
        if token in "{[":
            level += 1
        elif token in "}]":
            level -= 1
        elif level == depth:
            keys.add(m.group(1))
    return keys


def _option(argv: list[str], flag: str) -> str:
    return argv[argv.index(flag) + 1]


def _moved(argv: list[str], tmp: pathlib.Path, library: str | None = None) -> list[str]:
    """``argv`` with its output files in ``tmp``, its library ``library`` and its inputs relative to ROOT."""
    out = list(argv)
    for k, arg in enumerate(out[:-1]):
        if arg in ("--out", "--plot", "--csv"):
            out[k + 1] = str(tmp / pathlib.Path(out[k + 1]).name)
        elif arg == "--library" and library is not None:
            out[k + 1] = library
        elif arg == "--scene":
            out[k + 1] = str(ROOT / out[k + 1])
    return out


INFO_COMMANDS, INFO_SAMPLE = _block_after(lambda t: "pathgraph info " in t and "pathgraph build " in t)
PLAN_COMMANDS, PLAN_SAMPLE = _block_after(lambda t: "pathgraph plan " in t and "--scene" in t)


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    """The README's library, built by the README's build command."""
    (build,) = [c for c in _commands(INFO_COMMANDS) if c[0] == "build"]
    tmp = tmp_path_factory.mktemp("readme")
    argv = _moved(build, tmp)
    assert main(argv) == 0
    return _option(argv, "--out"), _option(build, "--out")


def test_the_readme_commands_are_the_same_library():
    (build,) = [c for c in _commands(INFO_COMMANDS) if c[0] == "build"]
    (again,) = [c for c in _commands(PLAN_COMMANDS) if c[0] == "build"]
    assert again == build  # "Planning queries" plans on the library "Primitive libraries" shows
    assert "--seed" not in build  # the default seed, as the README's note says
    assert re.search(r"The default seed is 0", README)


@pytest.mark.slow
def test_info_sample_is_what_info_prints(library, capsys):
    path, name = library
    (info,) = [c for c in _commands(INFO_COMMANDS) if c[0] == "info"]
    capsys.readouterr()
    assert main([info[0], path] + info[2:]) == 0
    printed = capsys.readouterr().out.replace(path, name).splitlines()
    sample = INFO_SAMPLE.splitlines()
    assert sample and printed
    k = 0  # sample lines in order; "    ..." stands for joint lines
    for line in sample:
        if line.strip() == "...":
            while k < len(printed) and re.match(r"    \w+: torque ", printed[k]) and printed[k] not in sample:
                k += 1
            continue
        assert k < len(printed), f"README's `pathgraph info` sample has a line more than the command prints: {line!r}"
        if line.lstrip().startswith("index ") and "B per primitive" in line:
            pattern = re.escape(line).replace(re.escape(re.search(r"(\d+) B per", line).group(1)), r"\d+", 1)
            assert re.fullmatch(pattern, printed[k]), f"README: {line!r}\nprinted: {printed[k]!r}"
        else:
            assert _agrees(printed[k], line), f"README: {line!r}\nprinted: {printed[k]!r}"
        k += 1
    assert k == len(printed), f"`pathgraph info` prints lines the README's sample lacks: {printed[k:]}"


@pytest.mark.slow
def test_plan_sample_is_what_plan_prints(library, tmp_path, capsys):
    path, _ = library
    (plan,) = [c for c in _commands(PLAN_COMMANDS) if c[0] == "plan"]
    argv = _moved(plan, tmp_path, library=path)
    if "--timeout" not in argv:  # the same answer, on a machine loaded enough to need more than 5 s
        argv += ["--timeout", "60"]
    capsys.readouterr()
    assert main(argv) == 0
    printed = capsys.readouterr().out.splitlines()
    (line,) = [ln for ln in PLAN_SAMPLE.splitlines() if ln.strip()]
    # everything exact but the planning time
    head, time = re.fullmatch(rf"(.*; planned in ){NUMBER}( ms)", line).group(1, 2)
    got = re.fullmatch(rf"(.*; planned in ){NUMBER}( ms)", printed[0])
    assert got and got.group(2) == time and _agrees(got.group(1), head), f"README: {line!r}\nprinted: {printed[0]!r}"
    for flag in ("--out", "--csv", "--plot"):
        if flag in argv:
            assert f"wrote {_option(argv, flag)}" in printed

    # the plan JSON sample: the same fields at the top and in a route entry
    sample = next(text for lang, text in _blocks() if lang == "json" and '"joint_names"' in text)
    written = json.loads(pathlib.Path(_option(argv, "--out")).read_text())
    top = _keys(sample, depth=1)
    assert top == set(written), f"README's plan.json sample: {sorted(top)}; written: {sorted(written)}"
    route = re.search(r'"route": (\[.*?\}\])', sample, re.S).group(1)
    assert _keys(route, depth=2) == set(written["route"][0])
    assert re.search(rf'"duration": {written["duration"]:.4f}' if SAME_VERSIONS else r'"duration": \d', sample)


@pytest.mark.slow
def test_python_plan_sample(library):
    import pathgraph as pg

    path, _ = library
    block = next(text for lang, text in _blocks() if lang == "python" and "print(plan)" in text and "pg.Scene(" in text)
    namespace = {}
    setup = [ln for ln in block.splitlines() if ln.startswith(("start =", "goal =", "scene ="))]
    exec("\n".join(setup), {"pg": pg}, namespace)
    said = re.search(r"print\(plan\)\s+# (Plan\(.*\))", block).group(1)
    lib = pg.Library.open(path)
    assert _agrees(repr(lib.plan(namespace["start"], namespace["goal"], namespace["scene"])), said)
    # "`--scene` omitted, the straight line is free and taken: `direct plan: ... s`" (the CLI's line, whose
    # format test_plan_sample_is_what_plan_prints checks)
    (plan,) = [c for c in _commands(PLAN_COMMANDS) if c[0] == "plan"]
    start, goal = ([float(v) for v in _option(plan, flag).split(",")] for flag in ("--start", "--goal"))
    free = lib.plan(start, goal)
    said = re.search(r"`(direct plan: \d+\.\d{4} s)`", README).group(1)
    assert _agrees(f"{free.method} plan: {free.duration:.4f} s", said)


def test_the_public_api_section_lists_pathgraph_all():
    import pathgraph as pg

    section = README.split("## The public API", 1)[1].split("\n## ", 1)[0]
    table = section.split("| for | names |", 1)[1].split("\n\n", 1)[0]
    listed = set(re.findall(r"`(\w+)`", table))
    assert listed == set(pg.__all__), listed ^ set(pg.__all__)
    for name in listed:
        assert getattr(pg, name) is not None


MOVEIT_COMMANDS, MOVEIT_SAMPLE = _block_after(lambda t: "pathgraph plan " in t and "--request" in t)


def _pasted(text: str, tmp: pathlib.Path) -> tuple[str, pathlib.Path]:
    """A README block as pasted: its ``F=...; B=...`` expanded, the dataset where the tests find it (``../shared``
    beside the checkout, or PATHGRAPH_SHARED), its library ``mbm.db`` in ``tmp``."""
    from conftest import shared_path

    data = shared_path("data", "motionbenchmaker")
    text = text.replace("../shared/data/motionbenchmaker", str(data))
    first = text.splitlines()[0].split("#", 1)[0]
    for name, value in re.findall(r"(\w+)=(\S+?);?(?:\s|$)", first):
        text = text.replace(f"${name}", value.replace("$F", str(data)))
    return text.replace("mbm.db", str(tmp / "mbm.db")), data


@pytest.mark.slow
def test_moveit_sample_works_when_pasted(tmp_path, capsys):
    """The MoveIt section's commands and Python, as pasted: each command exits 0; the request's stderr line is
    the sample's, its summary the sample's but for the planning time (a 100-primitive library: a few seconds)."""
    text, data = _pasted(MOVEIT_COMMANDS, tmp_path)
    if not data.is_dir():
        pytest.skip(f"MotionBenchMaker data not present ({data})")
    said_err, said_out = [ln for ln in MOVEIT_SAMPLE.splitlines() if ln.strip()]
    for argv in _commands(text):
        argv = _moved(argv, tmp_path)
        capsys.readouterr()
        assert main(argv) == 0, argv
        out, err = capsys.readouterr()
        if "--request" in argv:
            assert err.endswith("\n") and _agrees(err[:-1], said_err), f"README: {said_err!r}\nprinted: {err!r}"
            head, time = re.fullmatch(rf"(.*; planned in ){NUMBER}( ms)", said_out).group(1, 2)
            got = re.fullmatch(rf"(.*; planned in ){NUMBER}( ms)", out.splitlines()[0])
            assert got and got.group(2) == time and _agrees(got.group(1), head), out
        elif argv[0] == "plan":
            assert err == "" and "certificate passed" in out, (argv, out, err)
    block = next(t for lang, t in _blocks() if lang == "python" and "plan_request(" in t)
    code, _ = _pasted(block, tmp_path)
    capsys.readouterr()
    exec(code, {})
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("True ['planner_id BKPIECEGood',") and printed[1] == "True", printed
