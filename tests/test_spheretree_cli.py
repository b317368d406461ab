"""The ``fibrewrap tree`` and ``fibrewrap quality`` commands."""

import json

import trimesh

from fibrewrap.cli import main
from fibrewrap.spheretree import read_sph


def test_tree_then_quality(tmp_path, capsys):
    mesh = tmp_path / "box.stl"
    trimesh.creation.box(extents=(0.02, 0.01, 0.01)).export(mesh)
    out = tmp_path / "box.sph"
    argv = ["tree", str(mesh), "--method", "burst", "--levels", "3", "--branching", "4"]
    argv += ["--mesh-units", "m"]
    assert main([*argv, "--samples", "100", "-o", str(out), "--quiet"]) == 0
    tree = read_sph(out)
    assert tree.levels == 3 and tree.branching == 4
    quality = ["quality", str(mesh), str(out), "--mesh-units", "m", "--samples", "2000"]
    assert main([*quality, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    leaves = report["levels"][-1]
    assert leaves["coverage"] == 1.0 and leaves["parents_enclose"] == 1.0
    assert report["exact_coverage"] == 1.0
    # mesh in metres, tree in mm: the box is 20 mm long
    assert abs(report["bbox_diagonal"] - (400 + 100 + 100) ** 0.5) < 1e-6


def test_bad_input_exits_2_with_one_line(tmp_path, capsys):
    assert main(["tree", str(tmp_path / "none.stl"), "-o", str(tmp_path / "x.sph")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fibrewrap: error:") and "none.stl" in err and "\n" not in err
    bad = tmp_path / "bad.sph"
    bad.write_text("2 2\n0 0 0\n")
    mesh = tmp_path / "box.stl"
    trimesh.creation.box().export(mesh)
    assert main(["quality", str(mesh), str(bad), "--mesh-units", "mm"]) == 2
    assert "bad.sph" in capsys.readouterr().err
