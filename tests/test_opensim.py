"""from-opensim and the .sto export, checked against OpenSim itself (the ``opensim`` package).

A small model is built here with OpenSim's own API: two bodies with mesh geometry (one
mesh on an offset frame, scaled, its file name in another case than on disk), a pin
joint, two Blankevoort1991Ligaments, and a three-row .mot in degrees.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

if os.environ.get("FIBREWRAP_REQUIRE_OPENSIM"):  # .ci/run: installed, never skipped
    import opensim as osim
else:
    osim = pytest.importorskip(
        "opensim", reason="the opensim package is not installed (pip install 'fibrewrap[opensim]')"
    )
trimesh = pytest.importorskip("trimesh")

from fibrewrap import Blankevoort, load_scene, run_scene  # noqa: E402
from fibrewrap.interop import import_opensim  # noqa: E402
from fibrewrap.interop.osim_forces import DEFAULT_LIGAMENT_CURVE  # noqa: E402
from fibrewrap.results.tables import read_table  # noqa: E402

ANGLES = (0.0, 20.0, 40.0)  # the .mot rows, degrees
LIGAMENTS = (  # name, origin (upper), insertion (lower), stiffness N, slack length m
    ("lig_front", (0.03, -0.005, 0.01), (0.03, -0.01, 0.0), 800.0, 0.030),
    ("lig_back", (-0.03, -0.005, -0.01), (-0.028, -0.02, 0.005), 500.0, 0.060),
)


def build_model(folder):
    """Write two.osim, flex.mot and the meshes into ``folder``; return the .osim path."""
    (folder / "Geometry").mkdir(parents=True, exist_ok=True)
    trimesh.creation.box(extents=(0.04, 0.02, 0.04)).export(folder / "Geometry" / "upper.stl")
    trimesh.creation.icosphere(2, radius=0.015).export(folder / "Geometry" / "Lower.STL")
    m = osim.Model()
    m.setName("two_bodies")
    up = osim.Body("upper", 1.0, osim.Vec3(0), osim.Inertia(0.01))
    lo = osim.Body("lower", 1.0, osim.Vec3(0, -0.01, 0), osim.Inertia(0.01))
    m.addBody(up)
    m.addBody(lo)
    up.attachGeometry(osim.Mesh("upper.stl"))
    rot = osim.Rotation(0.3, osim.Vec3(0, 0, 1))
    off = osim.PhysicalOffsetFrame(
        "lower_geom_frame", lo, osim.Transform(rot, osim.Vec3(0, -0.005, 0))
    )
    lo.addComponent(off)
    mesh = osim.Mesh("lower.stl")  # on disk: Lower.STL
    mesh.set_scale_factors(osim.Vec3(1.0, 1.2, 0.9))
    off.attachGeometry(mesh)
    z = osim.Vec3(0)
    m.addJoint(osim.WeldJoint("weld", m.getGround(), osim.Vec3(0, 0.1, 0), z, up, z, z))
    pin = osim.PinJoint("knee", up, osim.Vec3(0, -0.03, 0), z, lo, osim.Vec3(0, 0.02, 0), z)
    pin.updCoordinate().setName("flex")
    m.addJoint(pin)
    for name, a, b, k, slack in LIGAMENTS:
        lig = osim.Blankevoort1991Ligament(name, up, osim.Vec3(*a), lo, osim.Vec3(*b))
        lig.set_linear_stiffness(k)
        lig.set_slack_length(slack)
        lig.set_transition_strain(0.05)
        m.addForce(lig)
    m.finalizeConnections()
    m.printToXML(str(folder / "two.osim"))
    rows = "".join(f"{0.5 * i}\t{a}\n" for i, a in enumerate(ANGLES))
    (folder / "flex.mot").write_text(
        f"flex\nversion=1\nnRows={len(ANGLES)}\nnColumns=2\ninDegrees=yes\nendheader\n"
        f"time\tflex\n{rows}"
    )
    return folder / "two.osim"


def opensim_ligaments(model_path, angle_deg):
    """{name: (length, strain, spring force)} from OpenSim at one pin angle."""
    m = osim.Model(str(model_path))
    state = m.initSystem()
    m.getCoordinateSet().get("flex").setValue(state, math.radians(angle_deg))
    m.realizeVelocity(state)
    out = {}
    for name, *_ in LIGAMENTS:
        lig = osim.Blankevoort1991Ligament.safeDownCast(m.getForceSet().get(name))
        out[name] = (lig.getLength(state), lig.getStrain(state), lig.getSpringForce(state))
    return out


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    folder = tmp_path_factory.mktemp("osim")
    model = build_model(folder)
    result = import_opensim(model, folder / "scene", motion=folder / "flex.mot", spheres=12)
    return model, folder, result


@pytest.fixture(scope="module")
def run_out(imported):
    _model, folder, result = imported
    summary = run_scene(result.scene, folder / "out", quiet=True, workers=1)
    return folder / "out", summary


def test_import_writes_scene_and_motion(imported):
    model, _folder, result = imported
    assert result.bodies == ["upper", "lower"] and result.fibres == ["lig_front", "lig_back"]
    assert result.skipped == [] and result.steps == len(ANGLES)
    scene = load_scene(result.scene)
    assert scene.units == "m" and scene.motion.n_steps == len(ANGLES)
    assert scene.bodies[1].mesh.name == "Lower.STL" and scene.bodies[1].mesh_scale == (1, 1.2, 0.9)
    np.testing.assert_array_equal(scene.coordinate.values, [0.0, 0.5, 1.0])
    for f, (name, *_rest, k, slack) in zip(scene.fibres, LIGAMENTS, strict=True):
        assert f.name == name and f.rest_length == slack and f.spheres == 12
        assert f.material.k == k and f.material.transition_strain == 0.05
    text = result.scene.read_text()
    assert 'units = "m"' in text and "two.osim" in text


def test_fibre_lengths_equal_opensims(imported, run_out):
    """Fibres that touch nothing: fibrewrap's length is OpenSim's ligament length, 1e-9."""
    model, _folder, _result = imported
    out, summary = run_out
    assert summary.exit_code == 0
    steps = read_table(out / "steps.csv")
    assert np.all(steps["contacts_fibre_body"] == 0) and np.all(steps["contacts_fibre_fibre"] == 0)
    fibres = read_table(out / "fibres.csv")
    for step, angle in enumerate(ANGLES):
        ref = opensim_ligaments(model, angle)
        for name, (length, _strain, force) in ref.items():
            row = (fibres["step"] == step) & (fibres["fibre"] == name)
            got = fibres["length"][row][0]
            assert abs(got - length) <= 1e-9 * length, (step, name, got, length)
            assert abs(fibres["max_force"][row][0] - force) <= 1e-6 * max(force, 1.0)


def test_sto_read_back_by_opensim(imported, run_out):
    model, _folder, _result = imported
    out, _summary = run_out
    lengths = osim.TimeSeriesTable(str(out / "lengths.sto"))
    forces = osim.TimeSeriesTable(str(out / "forces.sto"))
    assert list(lengths.getColumnLabels()) == ["lig_front", "lig_back"]
    np.testing.assert_array_equal(list(lengths.getIndependentColumn()), [0.0, 0.5, 1.0])
    assert lengths.getTableMetaDataAsString("length_units") == "m"
    for step, angle in enumerate(ANGLES):
        ref = opensim_ligaments(model, angle)
        for name, (length, _strain, force) in ref.items():
            assert lengths.getDependentColumn(name).to_numpy()[step] == pytest.approx(length, 1e-9)
            assert forces.getDependentColumn(name).to_numpy()[step] == pytest.approx(force, 1e-6)


def test_law_equals_opensims_at_ten_strains(imported):
    """Blankevoort as imported against Blankevoort1991Ligament's spring force, ten strains."""
    model_path, _folder, result = imported
    material = load_scene(result.scene).fibres[0].material
    m = osim.Model(str(model_path))
    lig = osim.Blankevoort1991Ligament.safeDownCast(m.getForceSet().get("lig_front"))
    state = m.initSystem()
    length = lig.getLength(state)
    strains = np.array([-0.05, 0.0, 0.01, 0.025, 0.049, 0.05, 0.051, 0.08, 0.15, 0.3])
    for e in strains:
        lig.set_slack_length(length / (1.0 + e))
        state = m.initSystem()
        m.realizeVelocity(state)
        e_os, f_os = lig.getStrain(state), lig.getSpringForce(state)
        assert e_os == pytest.approx(e, abs=1e-12)
        assert float(material.force(e_os)) == pytest.approx(f_os, rel=1e-12, abs=1e-12)
    assert isinstance(material, Blankevoort)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "fibrewrap", *map(str, args)],
                          capture_output=True, text=True)  # fmt: skip


def test_plugin_types_and_missing_meshes_named(imported, tmp_path):
    """A JAM-like model: a plugin force and contact mesh, a moving point, a missing mesh."""
    model, _folder, _result = imported
    text = model.read_text()
    start = text.index('<Blankevoort1991Ligament name="lig_front">')
    end = text.index("</Blankevoort1991Ligament>", start) + len("</Blankevoort1991Ligament>")
    moving = text[start:end].replace("lig_front", "lig_moving")
    moving = moving.replace('<PathPoint name="p2">', '<MovingPathPoint name="p2">', 1)
    moving = moving.replace("</PathPoint>\n", "</PathPoint>\n", 1)
    i = moving.index("<MovingPathPoint")
    j = moving.index("</PathPoint>", i)
    moving = moving[:j] + "</MovingPathPoint>" + moving[j + len("</PathPoint>") :]
    plugin = '<Smith2018ArticularContactForce name="tf_contact"/>'
    text = text[:start] + plugin + moving + text[start:]
    text = text.replace("<components>", '<components><Smith2018ContactMesh name="cart"/>', 1)
    extra = (
        '<Mesh name="extra"><socket_frame>..</socket_frame>'
        "<mesh_file>no_such.stl</mesh_file></Mesh>"
    )
    text = text.replace("<attached_geometry>", "<attached_geometry>" + extra, 1)
    bad = tmp_path / "jam.osim"
    bad.write_text(text)
    (tmp_path / "Geometry").symlink_to(model.parent / "Geometry")
    r = _cli("from-opensim", bad, "--motion", model.parent / "flex.mot", "-o", tmp_path / "s")
    assert r.returncode == 0, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 3, lines
    assert any("Smith2018ArticularContactForce 'tf_contact': not a ligament" in ln for ln in lines)
    assert any("'extra'" in ln and "no_such.stl" in ln and "not found" in ln for ln in lines)
    assert any("'lig_moving'" in ln and "MovingPathPoint" in ln for ln in lines)
    scene_text = (tmp_path / "s" / "scene.toml").read_text()
    assert "# Not imported:" in scene_text and "tf_contact" in scene_text
    scene = load_scene(tmp_path / "s" / "scene.toml")
    assert [f.name for f in scene.fibres] == ["lig_front", "lig_back"]


@pytest.mark.parametrize(
    "edit, expected",
    [
        (lambda t: t[: len(t) // 2], "expected an OpenSim model file (XML)"),
        (
            lambda t: t.replace("<PinJoint", "<MyPluginJoint").replace(
                "</PinJoint", "</MyPluginJoint"
            ),
            "joint 'knee': expected a stock OpenSim joint type",
        ),
        (
            lambda t: t.replace("<location>0.029999999999999999", "<location>x"),
            "path point 'p1': location: expected numbers",
        ),
    ],
)
def test_bad_model_one_line_exit_2_nothing_written(imported, tmp_path, edit, expected):
    model, _folder, _result = imported
    bad = tmp_path / "bad.osim"
    bad.write_text(edit(model.read_text()))
    (tmp_path / "Geometry").symlink_to(model.parent / "Geometry")
    r = _cli("from-opensim", bad, "--motion", model.parent / "flex.mot", "-o", tmp_path / "s")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and str(bad) in r.stderr
    assert expected in r.stderr, r.stderr
    assert not (tmp_path / "s").exists()


def test_bad_motion_one_line(imported, tmp_path):
    model, _folder, _result = imported
    mot = tmp_path / "bad.mot"
    mot.write_text("x\ninDegrees=yes\nendheader\ntime\tknee_angle\n0\t1\n")
    r = _cli("from-opensim", model, "--motion", mot, "-o", tmp_path / "s")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{mot}: expected columns named after the model's coordinates (flex)" in r.stderr
    mot.write_text("x\ninDegrees=yes\nendheader\ntime\tflex\n0\t1\n0.5\n")
    r = _cli("from-opensim", model, "--motion", mot, "-o", tmp_path / "s")
    assert r.returncode == 2 and f"{mot}: line 6: expected 2 numbers" in r.stderr
    assert not (tmp_path / "s").exists()


def test_old_ligament_polynomial_equals_opensims_tension(tmp_path):
    """OpenSim's Ligament with a PolynomialFunction force-length curve: the imported
    polynomial law equals OpenSim's tension at ten strains."""
    model_path = build_model(tmp_path)
    m = osim.Model(str(model_path))
    up, lo = m.getBodySet().get("upper"), m.getBodySet().get("lower")
    lig = osim.Ligament()
    lig.setName("old")
    lig.set_pcsa_force(300.0)
    # f(x) = 2 (x - 1) + 10 (x - 1)^2 of the normalised length x, highest power first
    lig.set_force_length_curve(osim.PolynomialFunction(osim.Vector([10.0, -18.0, 8.0])))
    lig.updGeometryPath().appendNewPathPoint("a", up, osim.Vec3(0.03, -0.005, 0.01))
    lig.updGeometryPath().appendNewPathPoint("b", lo, osim.Vec3(0.03, -0.01, 0.0))
    lig.set_resting_length(0.05)
    m.addForce(lig)
    m.finalizeConnections()
    m.printToXML(str(tmp_path / "old.osim"))
    result = import_opensim(tmp_path / "old.osim", tmp_path / "scene", ligaments=["old"])
    fibre = load_scene(result.scene).fibres[0]
    assert fibre.rest_length == 0.05 and fibre.material.coefficients == (600.0, 3000.0)
    state = m.initSystem()
    length = lig.getLength(state)
    for e in (0.0, 0.01, 0.02, 0.05, 0.08, 0.1, 0.15, 0.2, 0.3, 0.5):
        lig.set_resting_length(length / (1.0 + e))
        state = m.initSystem()
        m.realizeDynamics(state)
        got = float(fibre.material.force(e))
        assert got == pytest.approx(lig.getTension(state), rel=1e-9, abs=1e-9)


def _old_ligament_model(folder, curves):
    """two.osim with Ligaments {name: force_length_curve or None (OpenSim's default)}."""
    model_path = build_model(folder)
    m = osim.Model(str(model_path))
    up, lo = m.getBodySet().get("upper"), m.getBodySet().get("lower")
    for name, curve in curves.items():
        lig = osim.Ligament()
        lig.setName(name)
        lig.set_pcsa_force(300.0)
        if curve is not None:
            lig.set_force_length_curve(curve)
        lig.updGeometryPath().appendNewPathPoint("a", up, osim.Vec3(0.03, -0.005, 0.01))
        lig.updGeometryPath().appendNewPathPoint("b", lo, osim.Vec3(0.03, -0.01, 0.0))
        lig.set_resting_length(0.05)
        m.addForce(lig)
    m.finalizeConnections()
    m.printToXML(str(folder / "old.osim"))
    return m, folder / "old.osim"


def _spline_curve(kind, x, y):
    f = kind()
    if kind is osim.GCVSpline:
        f.setDegree(5)
    for a, b in zip(x, y, strict=True):
        f.addPoint(a, b)
    return f


def test_old_ligament_splines_equal_opensims_tension(tmp_path):
    """OpenSim's Ligament with its default SimmSpline (which OpenSim leaves out of the file),
    a SimmSpline and a PiecewiseLinearFunction of its own: the imported spline laws equal
    OpenSim's tension at ten strains; a GCVSpline is named as not imported."""
    x, y = (0.95, 1.0, 1.04, 1.1, 1.25, 1.4), (0.0, 0.0, 0.05, 0.3, 1.0, 1.8)
    curves = {
        "default": None,
        "simm": _spline_curve(osim.SimmSpline, x, y),
        "linear": _spline_curve(osim.PiecewiseLinearFunction, x, y),
        "gcv": _spline_curve(osim.GCVSpline, x, y),
        "line": osim.LinearFunction(2.0, -2.0),  # f(x) = 2 x - 2: a polynomial law
    }
    m, path = _old_ligament_model(tmp_path, curves)
    assert "force_length_curve" not in path.read_text().split('<Ligament name="default">')[1][:400]
    result = import_opensim(path, tmp_path / "scene", ligaments=list(curves))
    assert [ln for ln in result.skipped if "'gcv'" in ln and "GCVSpline" in ln]
    fibres = {f.name: f for f in load_scene(result.scene).fibres}
    assert sorted(fibres) == ["default", "line", "linear", "simm"]
    assert fibres["linear"].material.degree == 1 and fibres["simm"].material.degree == 3
    assert fibres["default"].material.x == DEFAULT_LIGAMENT_CURVE[0]
    assert fibres["line"].material.coefficients == (600.0,)
    state = m.initSystem()
    for name in ("default", "simm", "linear", "line"):
        lig = osim.Ligament.safeDownCast(m.getForceSet().get(name))
        material = fibres[name].material
        assert fibres[name].rest_length == 0.05
        length = lig.getLength(state)
        for e in (-0.02, 0.0, 0.01, 0.03, 0.05, 0.08, 0.15, 0.3, 0.5, 0.75):
            lig.set_resting_length(length / (1.0 + e))
            state = m.initSystem()
            m.realizeDynamics(state)
            got = float(material.force(length / lig.get_resting_length() - 1.0))
            assert got == pytest.approx(lig.getTension(state), rel=1e-12, abs=1e-9), (name, e)


# ---- motions as body poses: BodyKinematics and tables of frame outputs -------------------

FLEX = np.linspace(0.0, 90.0, 11)  # degrees; the Analyze tool splines at least 6 rows


@pytest.fixture(scope="module")
def posed(tmp_path_factory):
    """A model with rotations about all three axes and mass centres off the origins, its
    11-row .mot, and the motion.csv from-opensim computes from it with OpenSim's kinematics."""
    folder = tmp_path_factory.mktemp("poses")
    m = osim.Model(str(build_model(folder)))
    weld = m.getJointSet().get("weld")
    weld.upd_frames(0).set_orientation(osim.Vec3(0.3, -0.4, 0.5))
    m.getBodySet().get("upper").setMassCenter(osim.Vec3(0.01, 0.02, -0.005))
    m.printToXML(str(folder / "posed.osim"))
    rows = "".join(f"{0.1 * i:.1f}\t{float(a)!r}\n" for i, a in enumerate(FLEX))
    (folder / "flex11.mot").write_text(
        f"flex\nversion=1\nnRows={len(FLEX)}\nnColumns=2\ninDegrees=yes\nendheader\n"
        f"time\tflex\n{rows}"
    )
    result = import_opensim(folder / "posed.osim", folder / "coords", motion=folder / "flex11.mot")
    return folder, read_table(result.motion)


def _poses(table) -> np.ndarray:
    """(rows of the motion.csv, 16) matrices."""
    return np.stack([table[f"m{i}{j}"] for i in range(4) for j in range(4)], axis=1)


def _body_kinematics(folder) -> Path:
    """Run OpenSim's Analyze tool with a BodyKinematics analysis over flex11.mot."""
    tool = osim.AnalyzeTool()
    tool.setName("posed")
    tool.setModelFilename(str(folder / "posed.osim"))
    tool.setCoordinatesFileName(str(folder / "flex11.mot"))
    tool.setInitialTime(0.0)
    tool.setFinalTime(1.0)
    tool.setResultsDir(str(folder / "analyze"))
    tool.setLowpassCutoffFrequency(-1)
    tool.setOutputPrecision(17)  # the default 8 decimals would round the poses to 1e-8
    analysis = osim.BodyKinematics()
    analysis.setInDegrees(True)
    tool.updAnalysisSet().cloneAndAppend(analysis)
    tool.printToXML(str(folder / "analyze.xml"))
    osim.AnalyzeTool(str(folder / "analyze.xml")).run()
    return folder / "analyze" / "posed_BodyKinematics_pos_global.sto"


def test_body_kinematics_file_gives_the_poses_of_the_kinematics(posed, monkeypatch):
    folder, reference = posed
    path = _body_kinematics(folder)
    assert "upper_Ox" in path.read_text()
    monkeypatch.setitem(sys.modules, "opensim", None)  # read without the opensim package
    result = import_opensim(folder / "posed.osim", folder / "bk", motion=path)
    got = read_table(result.motion)
    assert list(got["body"]) == list(reference["body"])
    np.testing.assert_allclose(_poses(got), _poses(reference), rtol=0, atol=1e-9)
    text = result.scene.read_text()
    assert "BodyKinematics file posed_BodyKinematics_pos_global.sto" in text
    assert any("center_of_mass_X" in s for s in result.skipped)
    np.testing.assert_allclose(load_scene(result.scene).coordinate.values, 0.1 * np.arange(11))


def test_table_of_frame_outputs_gives_the_poses_of_the_kinematics(posed, monkeypatch):
    """analyzeVec3/analyzeRotation of the states, flattened: the upper body's own frame,
    and the lower body's mesh frame (an offset frame) instead of the body."""
    folder, reference = posed
    m = osim.Model(str(folder / "posed.osim"))
    state = m.initSystem()
    trajectory = osim.StatesTrajectory()
    for i, a in enumerate(FLEX):
        state.setTime(0.1 * i)
        m.getCoordinateSet().get("flex").setValue(state, math.radians(a))
        trajectory.append(state)
    states = trajectory.exportToTable(m)
    states.addTableMetaDataString("inDegrees", "no")
    controls = osim.TimeSeriesTable(states.getIndependentColumn())
    frames = "(/bodyset/upper|/bodyset/lower/lower_geom_frame)"
    vec = osim.StdVectorString
    table = osim.analyzeRotation(m, states, controls, vec([frames + r"\|rotation"])).flatten()
    position = osim.analyzeVec3(m, states, controls, vec([frames + r"\|position"])).flatten()
    for label in position.getColumnLabels():
        table.appendColumn(label, position.getDependentColumn(label))
    osim.STOFileAdapter.write(table, str(folder / "frames.sto"))
    monkeypatch.setitem(sys.modules, "opensim", None)
    result = import_opensim(folder / "posed.osim", folder / "fr", motion=folder / "frames.sto")
    np.testing.assert_allclose(_poses(read_table(result.motion)), _poses(reference), atol=1e-12)
    assert result.skipped == []


def _edit_bk(path, edit):
    lines = path.read_text().splitlines()
    return "\n".join(edit(lines)) + "\n"


def _drop_columns(lines, prefix):
    start = lines.index("endheader") + 1
    keep = [j for j, lab in enumerate(lines[start].split("\t")) if not lab.startswith(prefix)]
    return lines[:start] + ["\t".join(ln.split("\t")[j] for j in keep) for ln in lines[start:]]


@pytest.mark.parametrize(
    "edit, expected",
    [
        (lambda ls: _drop_columns(ls, "lower_O"), "expected the columns lower_X, lower_Y"),
        (lambda ls: [ln for ln in ls if not ln.startswith("inDegrees")], "inDegrees=yes or"),
        (lambda ls: ["Velocities", *ls[1:]], "got its Velocities"),
        (lambda ls: [*ls[:-1], ls[-1].rsplit("\t", 1)[0]], "expected 16 numbers"),
        (
            lambda ls: [*ls[:-1], ls[-1].replace("\t", "\tnan\t", 1).rsplit("\t", 1)[0]],
            "expected finite numbers",
        ),  # fmt: skip
        (lambda ls: ["DataType=Vec3", *ls], "expected a table of numbers (DataType=double)"),
    ],
)
def test_bad_pose_file_one_line_exit_2_nothing_written(posed, tmp_path, edit, expected):
    folder, _reference = posed
    path = folder / "analyze" / "posed_BodyKinematics_pos_global.sto"
    if not path.exists():
        _body_kinematics(folder)
    bad = tmp_path / "bad.sto"
    bad.write_text(_edit_bk(path, edit))
    r = _cli("from-opensim", folder / "posed.osim", "--motion", bad, "-o", tmp_path / "s")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and str(bad) in r.stderr
    assert expected in r.stderr, r.stderr
    assert not (tmp_path / "s").exists()


def test_frame_outputs_without_rotations_or_orthonormal_matrices_refused(posed, tmp_path):
    folder, _reference = posed
    head = "DataType=double\nversion=3\nendheader\ntime\t"
    cols = [f"/bodyset/{b}|position_{k}" for b in ("upper", "lower") for k in (1, 2, 3)]
    bad = tmp_path / "pos.sto"
    bad.write_text(head + "\t".join(cols) + "\n0\t" + "\t".join(["0.1"] * 6) + "\n")
    r = _cli("from-opensim", folder / "posed.osim", "--motion", bad, "-o", tmp_path / "s")
    assert r.returncode == 2 and "/bodyset/upper|rotation_1 to _9" in r.stderr, r.stderr
    cols += [f"/bodyset/{b}|rotation_{k}" for b in ("upper", "lower") for k in range(1, 10)]
    rot = ["2", "0", "0", "0", "1", "0", "0", "0", "1"]
    bad.write_text(head + "\t".join(cols) + "\n0\t" + "\t".join(["0.1"] * 6 + rot * 2) + "\n")
    r = _cli("from-opensim", folder / "posed.osim", "--motion", bad, "-o", tmp_path / "s")
    assert r.returncode == 2 and "expected a rotation matrix" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "s").exists()
