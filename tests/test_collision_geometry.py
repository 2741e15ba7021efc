"""Libraries and the collision geometry of their robot's files (docs/DESIGN.md, decision 12).

A build stores the geometry's digest and report (outside the content digest), ``pathgraph info`` prints it, a
library built with other geometry — or built before the digest was stored, for a robot whose pinocchio load
differs from its files — is refused on open with one line, and a swept-volume index of other geometry is not
used."""

from __future__ import annotations

import json

import pytest

import pathgraph as pg
from library_builders.build import BuildOptions, build_library
from pathgraph.faces.cli import main
from pathgraph.geometry.problem import mbm_robot
from pathgraph.library.data import LibraryData
from pathgraph.library.storage import LibraryFile, StorageError
from pathgraph.library.sweep import load_index

TINY = BuildOptions(primitives=12, seed=3, n_grid=20, resolution=0.05)


@pytest.fixture(scope="module")
def mbm_panda(mbm):
    return mbm_robot(mbm.parent)


@pytest.fixture(scope="module")
def mbm_library(mbm_panda, tmp_path_factory):
    """A tiny library of the MotionBenchMaker Panda, built by the URDF's path (as the CLI's --robot does)."""
    path = str(tmp_path_factory.mktemp("geometry") / "mbm.db")
    build_library(mbm_panda, path, TINY, robot_name=mbm_panda.collision_sources.urdf)
    return path


def _params(path: str) -> dict:
    lib = LibraryFile.open(path)
    try:
        return lib.meta("params")
    finally:
        lib.close()


def _set_params(path: str, params: dict) -> None:
    lib = LibraryFile.open(path)
    try:
        with lib.transaction() as c:
            lib.set_meta(c, "params", params)
    finally:
        lib.close()


def _copy(src: str, dst) -> str:
    import shutil

    shutil.copyfile(src, dst)
    return str(dst)


def test_the_build_stores_the_geometry_outside_the_digest(mbm_library, mbm_panda, tmp_path):
    params = _params(mbm_library)
    geo = params["collision_geometry"]
    assert geo["digest"] == mbm_panda.collision_geometry()["digest"]
    assert geo["rebuilt"] == ["link6.obj"]
    assert [e["geometry"] for e in geo["report"]] == [e["geometry"] for e in mbm_panda.collision_report()]
    digest = LibraryData.open(mbm_library).digest
    changed = _copy(mbm_library, tmp_path / "changed.db")
    _set_params(changed, {**params, "collision_geometry": {**geo, "digest": "0" * 16}})
    assert LibraryData.open(changed).digest == digest  # the geometry is outside the content digest
    index = LibraryFile.open(mbm_library)
    try:
        assert index.sweep_meta()["collision_geometry"] == geo["digest"]
    finally:
        index.close()


def test_info_prints_the_geometry(mbm_library, capsys):
    assert main(["info", mbm_library]) == 0
    out = capsys.readouterr().out
    assert "geometry   digest " in out and "rebuilt from the files: link6.obj" in out
    line = next(x for x in out.splitlines() if "panda_link6_0" in x)
    assert "link6.obj, 1308 triangles, 1308 loaded" in line and line.endswith(", rebuilt")
    assert main(["info", mbm_library, "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["collision_geometry"]["rebuilt"] == ["link6.obj"]
    (six,) = [e for e in info["collision_geometry"]["report"] if e["geometry"] == "panda_link6_0"]
    assert six["rebuilt"] and six["triangles_file"] == 1308 and six["triangles_agree"] < 1308


def test_a_library_from_before_the_digest_is_refused(mbm_library, mbm_panda, tmp_path, capsys):
    old = _copy(mbm_library, tmp_path / "old.db")
    params = _params(old)
    del params["collision_geometry"]
    _set_params(old, params)
    message = f"{old} was built with collision geometry that differs from its files (link6.obj); rebuild it"
    with pytest.raises(StorageError) as err:
        pg.Library.open(old)
    assert str(err.value) == message
    with pytest.raises(StorageError, match="differs from its files"):
        pg.Library.open(old, robot=mbm_panda)
    # the command line: one line on stderr, exit 2 (bad input), no traceback
    code = main(["plan", "--library", old, "--start", ",".join(["0"] * 7), "--goal", ",".join(["0.1"] * 7)])
    err_out = capsys.readouterr().err
    assert code == 2 and err_out.strip().endswith(message) and "Traceback" not in err_out
    # rebuilt: it opens (and the rebuilt file stores the digest)
    rebuilt = str(tmp_path / "rebuilt.db")
    build_library(mbm_panda, rebuilt, TINY, robot_name=mbm_panda.collision_sources.urdf)
    assert pg.Library.open(rebuilt).params["collision_geometry"]["digest"] == mbm_panda.collision_geometry()["digest"]


def test_another_digest_is_refused_naming_the_file(mbm_library, tmp_path):
    other = _copy(mbm_library, tmp_path / "other.db")
    params = _params(other)
    geo = params["collision_geometry"]
    report = [dict(e, digest="f" * 16) if e["geometry"] == "panda_link3_0" else e for e in geo["report"]]
    _set_params(other, {**params, "collision_geometry": {**geo, "digest": "1" * 16, "report": report}})
    with pytest.raises(StorageError, match=r"differs from its files \(link3\.obj\); rebuild it$"):
        pg.Library.open(other)


def test_an_index_of_other_geometry_is_not_used(mbm_library):
    lib = LibraryFile.open(mbm_library)
    try:
        params = lib.meta("params")
        digest = params["collision_geometry"]["digest"]
        with lib.snapshot():
            assert load_index(lib, params["robot_identity"], params["resolution"], digest) is not None
            assert load_index(lib, params["robot_identity"], params["resolution"], "0" * 16) is None
            assert load_index(lib, params["robot_identity"], params["resolution"], None) is None
    finally:
        lib.close()
    assert LibraryData.open(mbm_library).sweep is not None


def test_an_unaffected_robot_keeps_old_libraries(panda, tmp_path):
    """example-robot-data's Panda loads as its files say: a library stored before the digest still opens, and
    its content digest is the one it had."""
    path = str(tmp_path / "panda.db")
    summary = build_library(panda, path, TINY)
    params = _params(path)
    assert params["collision_geometry"]["rebuilt"] == []
    del params["collision_geometry"]
    _set_params(path, params)
    lib = pg.Library.open(path)
    assert lib.digest == summary.digest
