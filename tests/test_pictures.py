"""Issue 14: rendered pictures, animation, plots against the motion, flags, inputs, 3D view."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from fibrewrap.cli import main
from fibrewrap.errors import InputError
from fibrewrap.results import plots, store
from fibrewrap.results import series as S
from fibrewrap.results.outputs import PICTURES_SWITCH, Run, derive
from fibrewrap.results.tables import read_table
from fibrewrap.run import run_scene
from fibrewrap.scene.bodies import build_bodies, load_bodies
from fibrewrap.scene.schema import load_scene
from fibrewrap.simulate import body_poses, rest_lengths
from test_simulate import SCENE, make_scene

STEPS = 7
LIFT = 0.4  # mm a step: the ball moves up by this much


def write_scene(folder: Path, steps: int = STEPS, header: str = "lift", named: bool = True) -> Path:
    """The two-fibre ball scene of test_simulate, its motion with a coordinate column."""
    text = textwrap.dedent(SCENE)
    if named:
        text += 'coordinate = "ball lift"\nunit = "mm"\n'
    (folder / "scene.toml").write_text(text)
    with open(folder / "motion.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["step", "body", "tx", "ty", "tz", "rx", "ry", "rz", header])
        for s in range(steps):
            w.writerow([s, "ball", 0.0, LIFT * s, 0.1 * s, 0.0, 0.0, 0.0, LIFT * s])
    return folder / "scene.toml"


@pytest.fixture(scope="module")
def pictured(tmp_path_factory):
    """A run of the small scene with its pictures rendered for real (PyVista off screen)."""
    pytest.importorskip("pyvista")
    from fibrewrap.results import render

    if render.rendering_works():
        pytest.skip(f"no off-screen rendering here: {render.rendering_works()}")
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv(PICTURES_SWITCH, raising=False)
        tmp = tmp_path_factory.mktemp("pictured")
        scene = write_scene(tmp)
        summary = run_scene(scene, tmp / "out", quiet=True)
    return scene, tmp / "out", summary


def _run_of(scene_path: Path, summary) -> Run:
    scene = load_scene(scene_path)
    bodies = build_bodies(scene, load_bodies(scene), cache_dir=summary.out_dir / "cache")
    return Run(scene, bodies, list(summary.steps), summary.out_dir)


# --- the motion's own coordinate ------------------------------------------------------------


def test_the_motion_file_names_its_coordinate(tmp_path):
    scene = load_scene(write_scene(tmp_path))
    c = scene.coordinate
    np.testing.assert_allclose(c.values, LIFT * np.arange(STEPS))
    assert (c.name, c.unit) == ("ball lift", "mm") and c.values.dtype == np.float64
    assert S.motion_axis(scene) is c
    assert c.label == "ball lift (mm)" and c.at(2) == "ball lift 0.8 mm"
    # without [motion] coordinate the column's header names it; without the column: steps
    other = load_scene(write_scene(tmp_path, header="drawer", named=False))
    assert (other.coordinate.name, other.coordinate.unit) == ("drawer", "")
    assert S.motion_axis(other).label == "drawer"
    (tmp_path / "plain").mkdir()
    plain = load_scene(make_scene(tmp_path / "plain", steps=3))
    steps = S.motion_axis(plain)
    assert plain.coordinate is None and steps.is_step and steps.at(2) == "step 2"
    np.testing.assert_array_equal(steps.values, [0.0, 1.0, 2.0])


def test_a_coordinate_table_and_a_named_column_are_one_coordinate(tmp_path):
    """[motion] coordinate = { name, unit, values } (issue 13's spelling, from-opensim's and
    from-mujoco's) and coordinate = NAME, unit = UNIT for the file's column (issue 14's)."""
    column = load_scene(write_scene(tmp_path)).coordinate
    (tmp_path / "table").mkdir()
    path = write_scene(tmp_path / "table", named=False)
    values = ", ".join(repr(float(v)) for v in LIFT * np.arange(STEPS))
    with open(path.parent / "motion.csv", "w", newline="") as fh:  # the poses alone
        w = csv.writer(fh)
        for s in range(STEPS):
            w.writerow([s, "ball", 0.0, LIFT * s, 0.1 * s, 0.0, 0.0, 0.0])
    path.write_text(path.read_text() + "coordinate = { name = \"ball lift\", unit = \"mm\", "
                    f"values = [{values}] }}\n")  # fmt: skip
    table = load_scene(path).coordinate
    assert type(table) is type(column) and (table.name, table.unit) == (column.name, column.unit)
    np.testing.assert_array_equal(table.values, column.values)


@pytest.mark.parametrize(
    "rows, message",
    [
        ([[0, "ball", 0, 0, 0, 0, 0, 0, 0], [0, "post", 0, 0, 0, 0, 0, 0, 1]], "same value"),
        ([[0, "ball", 0, 0, 0, 0, 0, 0, 0], [1, "ball", 0, 0, 0, 0, 0, 0]], "every row or none"),
        ([[0, "ball", 0, 0, 0, 0, 0, 0, "nan"]], "coordinate"),
    ],
)
def test_a_bad_coordinate_column_is_refused(tmp_path, rows, message):
    write_scene(tmp_path)
    with open(tmp_path / "motion.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    with pytest.raises(InputError, match=message):
        load_scene(tmp_path / "scene.toml")


def test_a_bad_coordinate_name_is_refused(tmp_path):
    path = write_scene(tmp_path)
    path.write_text(path.read_text().replace('"ball lift"', '""'))
    with pytest.raises(InputError, match="motion.coordinate"):
        load_scene(path)


def test_the_medial_view_looks_from_the_scene_sides_midline(tmp_path):
    """+z is medial for a left limb (the ankle demo), lateral for a right one (the knee)."""
    from fibrewrap.results.render import views_for
    from fibrewrap.results.viewer import yaw

    left, right = views_for("left"), views_for("right")
    assert [v.name for v in left] == [v.name for v in right] == ["medial", "anterior", "posterior"]
    assert left[0].direction == (0.0, 0.0, 1.0) and right[0].direction == (0.0, 0.0, -1.0)
    assert left[1:] == right[1:]
    # the report's viewer turns to the same directions (0: from +z, -pi/2: from +x)
    assert [yaw(v) for v in left] == pytest.approx([0.0, -np.pi / 2, np.pi / 2])
    assert abs(yaw(right[0])) == pytest.approx(np.pi)
    path = write_scene(tmp_path)
    assert load_scene(path).side == "left"
    path.write_text('side = "right"\n' + path.read_text())
    scene = load_scene(path)
    assert scene.side == "right" and Run(scene, [], [], tmp_path).views == right


# --- discontinuities ------------------------------------------------------------------------


def test_a_jump_far_above_the_median_change_is_flagged():
    smooth = np.linspace(0.0, 10.0, 30)
    assert len(S.jumps_in(smooth)[0]) == 0
    assert len(S.jumps_in(np.exp(np.linspace(0.0, 1.0, 30)))[0]) == 0  # a curve is no jump
    planted = smooth.copy()
    planted[17:] += 4.0  # one change of 4.34 against a median of 0.34
    index, ratio = S.jumps_in(planted)
    assert list(index) == [17] and ratio[0] == pytest.approx(4.345 / 0.345, rel=1e-2)
    # a failed step (NaN) is left out, not a jump
    failed = smooth.copy()
    failed[5] = np.nan
    assert len(S.jumps_in(failed)[0]) == 0


def test_a_discontinuity_planted_in_a_run_is_flagged_with_its_contacts(tmp_path):
    scene_path = write_scene(tmp_path, steps=12)
    summary = run_scene(scene_path, tmp_path / "out", quiet=True, animation=False)
    run = _run_of(scene_path, summary)
    # plant a jump: from step 8 on the first fibre pulls 25 N harder, and at step 8 its
    # node 3 is pressed by the other fibre (a contact that changed)
    steps = list(run.results)
    for k in range(8, 12):
        r = steps[k]
        tensions = (r.tensions[0] + 25.0, *r.tensions[1:])
        flags = list(r.node_contact_fibre)
        flags[0] = flags[0].copy()
        flags[0][3] = k == 8 or flags[0][3]
        steps[k] = dataclasses.replace(r, tensions=tensions, node_contact_fibre=tuple(flags))
    d = derive(dataclasses.replace(run, results=steps))
    flagged = [(j.step, j.fibre, j.quantity) for j in d.jumps]
    assert (8, "over", "force") in flagged
    jump = next(j for j in d.jumps if (j.step, j.quantity) == (8, "force"))
    assert jump.after - jump.before > 24.0 and jump.ratio > S.JUMP_FACTOR
    assert "beside +nodes 3" in jump.contacts
    # the force plot rings it: the mark sits on the point after the jump
    data = plots.force_plot(tmp_path / "force.png", d.axis, d.series, run.fibre_names, d.jumps)
    x, y = data["Fibre force|jump over"]
    assert x[0] == pytest.approx(8 * LIFT) and y[0] == pytest.approx(jump.after)
    rows = plots.jump_rows(d.jumps, d.axis, "mm")
    assert any(r[0] == "7 → 8" and r[2] == "over" and "beside +nodes 3" in r[4] for r in rows)


# --- plots' data against the CSV files ------------------------------------------------------


def test_plots_show_the_values_of_the_tables(tmp_path):
    scene_path = write_scene(tmp_path)
    summary = run_scene(scene_path, tmp_path / "out", quiet=True, animation=False)
    out = tmp_path / "out"
    run = _run_of(scene_path, summary)
    d = derive(run)
    fibres = read_table(out / "fibres.csv")
    motion = read_table(tmp_path / "motion.csv")
    lift = {int(s): v for s, v in zip(motion["step"], motion["lift"], strict=True)}
    force = plots.force_plot(tmp_path / "f.png", d.axis, d.series, run.fibre_names, d.jumps)
    strain = plots.strain_plot(tmp_path / "s.png", d.axis, d.series, run.fibre_names, d.jumps)
    length = plots.length_plot(tmp_path / "l.png", d.series, run.fibre_names, "mm", d.jumps)
    rest = rest_lengths(run.scene)
    for f, name in enumerate(run.fibre_names):
        rows = fibres["fibre"] == name
        x, y = force[f"Fibre force|{name}"]
        # the force-displacement points are the values in fibres.csv, at the motion's lift
        np.testing.assert_array_equal(y, fibres["max_force"][rows])
        np.testing.assert_array_equal(x, [lift[int(s)] for s in fibres["step"][rows]])
        _, e = strain[f"Fibre strain (wrapped length / rest - 1)|{name}"]
        np.testing.assert_allclose(e, 100 * (fibres["length"][rows] / rest[f] - 1), rtol=1e-12)
        xs, ys = length[f"Wrapped against straight length|{name}"]
        np.testing.assert_array_equal(xs, fibres["straight_length"][rows])
        np.testing.assert_array_equal(ys, fibres["length"][rows])
    total = force["Fibre force|total"][1]
    by_step = [fibres["max_force"][fibres["step"] == s].sum() for s in range(STEPS)]
    np.testing.assert_allclose(total, by_step, rtol=1e-12)


def test_the_straight_line_plots_show_straight_csv_against_the_coordinate(tmp_path):
    """Issue 13's plots, drawn against issue 14's coordinate column, and the .sto files'
    time column: the same coordinate."""
    scene_path = write_scene(tmp_path)
    summary = run_scene(scene_path, tmp_path / "out", quiet=True, animation=False)
    out = tmp_path / "out"
    run = _run_of(scene_path, summary)
    d = derive(run)
    straight = read_table(out / "straight.csv")
    fibres = read_table(out / "fibres.csv")
    wrapped = plots.length_against_plot(tmp_path / "w.png", d.axis, d.series, run.fibre_names,
                                        "mm", d.jumps)  # fmt: skip
    depth = plots.depth_plot(tmp_path / "d.png", d.axis, d.series, run.fibre_names, "mm")
    lift = LIFT * np.arange(STEPS)
    for name in run.fibre_names:
        rows = straight["fibre"] == name
        title = "Wrapped length (solid) and straight line (dashed)"
        x, y = wrapped[f"{title}|{name} straight"]
        np.testing.assert_array_equal(x, lift)
        np.testing.assert_array_equal(y, straight["straight_length"][rows])
        np.testing.assert_array_equal(wrapped[f"{title}|{name}"][1],
                                      fibres["length"][fibres["fibre"] == name])  # fmt: skip
        x, y = depth[f"How deep the straight line goes into bone|{name}"]
        np.testing.assert_array_equal(x, lift)
        np.testing.assert_array_equal(y, straight["straight_depth"][rows])
    assert straight["straight_depth"].max() > 0  # the ball is in the way of the straight lines
    head = (out / "lengths.sto").read_text().split("endheader")[0]
    assert "time_is=ball lift" in head and "time_unit=mm" in head
    rows = (out / "lengths.sto").read_text().split("endheader\n")[1].splitlines()[1:]
    np.testing.assert_array_equal([float(r.split("\t")[0]) for r in rows], lift)
    page = (out / "report.html").read_text()
    assert "ball lift (mm) at max force" in page


def test_loads_are_the_forces_table_in_the_body_frame(tmp_path):
    scene_path = write_scene(tmp_path)
    summary = run_scene(scene_path, tmp_path / "out", quiet=True, animation=False)
    run = _run_of(scene_path, summary)
    d = derive(run)
    table = read_table(tmp_path / "out" / "forces.csv")
    assert S.loaded_bodies(d.loads, d.poses) == [0]  # the ball moves; the post does not
    data = plots.load_plot(tmp_path / "b.png", d.axis, d.series.steps, d.loads[0], "ball", "mm")
    rows = table["body"] == "ball"
    world = np.column_stack([table[k][rows] for k in ("fx", "fy", "fz", "mx", "my", "mz")])
    for s in range(STEPS):
        rot = body_poses(run.scene, s)[0][:3, :3]
        expect = np.r_[rot.T @ world[s, :3], rot.T @ world[s, 3:]]
        for k, c in enumerate(("Fx", "Fy", "Fz")):
            assert data[f"Force on the ball (its frame)|{c}"][1][s] == pytest.approx(expect[k])
        mz = data["Moment on the ball about its origin|Mz"][1][s]
        assert mz == pytest.approx(expect[5])
    # a rotated body: its frame's components, not the world's
    turned = np.tile(np.eye(4), (1, 1, 1, 1))
    turned[0, 0, :3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # 90 degrees about z
    r = dataclasses.replace(run.results[0], body_forces=np.array([[1.0, 0, 0, 0, 0, 2.0]]))
    np.testing.assert_allclose(S.body_loads([r], turned)[0, 0], [0, -1, 0, 0, 0, 2.0], atol=1e-15)


def test_the_contact_map_is_the_nodes_table(tmp_path):
    scene_path = write_scene(tmp_path)
    summary = run_scene(scene_path, tmp_path / "out", quiet=True, animation=False)
    run = _run_of(scene_path, summary)
    d = derive(run)
    nodes = read_table(tmp_path / "out" / "nodes.csv")
    drawn = plots.contact_map_plot(tmp_path / "c.png", d.contacts, d.series.steps,
                                   run.fibre_names, run.scene.body_names)  # fmt: skip
    for name in run.fibre_names:
        body, fibre = drawn[name]
        rows = nodes["fibre"] == name
        n = int(rows.sum() // STEPS)
        touches_body = nodes["contact_body"][rows].reshape(STEPS, n) > 0
        touches_fibre = nodes["contact_fibre"][rows].reshape(STEPS, n) > 0
        np.testing.assert_array_equal(body >= 0, touches_body)
        np.testing.assert_array_equal(fibre >= 0, touches_fibre)
        assert touches_body.any()
        # the only bone a node rests on here is the ball (the post holds the ends)
        assert set(np.unique(body[touches_body])) == {0}
        other = 1 - run.fibre_names.index(name)
        assert set(np.unique(fibre[touches_fibre])) <= {other}


# --- the input summary ----------------------------------------------------------------------


def test_the_input_summary_lists_bodies_fibres_and_settings(tmp_path):
    from fibrewrap.results.inputs import body_rows, fibre_rows, material_text, setting_rows

    scene_path = write_scene(tmp_path, steps=2)
    summary = run_scene(scene_path, tmp_path / "out", quiet=True, animation=False)
    run = _run_of(scene_path, summary)
    rows = body_rows(run.scene, run.bodies)
    assert [r[0] for r in rows] == ["ball", "post"]
    assert rows[0][2] == str(len(run.bodies[0].mesh.faces)) and rows[0][4] == "1"
    assert rows[0][5] == "0 mm"  # an exact sphere does not protrude
    fib = fibre_rows(run.scene, rest_lengths(run.scene))
    assert fib[0][3] == "Funk: A = 2 N, B = 20, tension only"
    assert material_text(run.scene.fibres[1].material).startswith("Blankevoort: stiffness = 50 N")
    assert fib[0][4] == f"{rest_lengths(run.scene)[0]:.4g} mm" and fib[0][5:] == ("25", "0.6 mm")
    settings = dict(setting_rows(run.scene))
    assert settings["solver tolerance"] == "1e-08" and "ball lift (mm)" in settings["motion"]
    assert settings["side"] == "left (the medial view looks from +z)"
    page = (tmp_path / "out" / "report.html").read_text()
    for text in ("Funk: A = 2 N", "max protrusion", "ball lift (mm)", "cores"):
        assert text in page


def test_max_protrusion_of_a_tree_is_how_far_its_leaves_stand_out():
    import trimesh

    from fibrewrap.results.inputs import max_protrusion
    from fibrewrap.scene.bodies import Body

    box = trimesh.creation.box(extents=(10.0, 10.0, 10.0))
    leaves = np.array([[0.0, 0.0, 4.0], [0.0, 0.0, 0.0]])
    body = Body("box", box, leaves, np.array([1.5, 2.0]), tree_source="built")
    assert max_protrusion(body) == pytest.approx(0.5)  # 4 + 1.5 - 5


# --- the pictures, the animation, the report ------------------------------------------------


@pytest.mark.pictures
def test_a_run_renders_figure_pictures_and_animation(pictured):
    import imageio_ffmpeg

    _, out, summary = pictured
    figure = np.asarray(Image.open(out / "figure.png").convert("RGB"))
    assert figure.shape[0] > 1000 and figure.std() > 20  # nine panels, not blank
    names = sorted(p.name for p in (out / "pictures").iterdir())
    assert names == sorted(f"{v}_{k}.png" for v in ("medial", "anterior", "posterior")
                           for k in ("fibres", "tension"))  # fmt: skip
    a = np.asarray(Image.open(out / "pictures" / "medial_fibres.png").convert("RGB"), float)
    b = np.asarray(Image.open(out / "pictures" / "medial_tension.png").convert("RGB"), float)
    assert a.shape == b.shape and np.abs(a - b).mean() > 0.5  # the two colourings differ
    reader = imageio_ffmpeg.read_frames(str(out / "animation.mp4"))
    meta = next(reader)
    frames = [np.frombuffer(f, np.uint8) for f in reader]
    assert len(frames) == STEPS and tuple(meta["size"]) == (800, 592)
    assert np.abs(frames[0].astype(int) - frames[-1]).mean() > 0.5  # the picture moves
    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames == STEPS
    files = json.loads((out / "result.json").read_text())["files"]
    assert Path(files["animation"]).is_file()
    assert Path(files["pictures/medial_fibres.png"]).is_file()
    assert set(summary.timings) == {"solve", "depths", "pictures", "animation", "report"}


def test_labels_stand_on_the_bones_they_name():
    from fibrewrap.results.render import id_colour, label_points

    picture = np.full((120, 160, 3), 255, np.uint8)
    picture[10:110, 5:60] = np.rint(np.array(id_colour(1)) * 255)  # body 1 on the left
    picture[:, 100:] = np.rint(np.array(id_colour(0)) * 255)  # body 0 on the right
    picture[40:80, 110:130] = 0  # a fibre in front of body 0
    picture[0:5, 70:75] = np.rint(np.array(id_colour(2)) * 255)  # a sliver of body 2
    seen = dict(label_points(picture, 3))
    assert set(seen) == {0, 1}  # too little of body 2 is seen to write its name on
    assert 5 + 12 <= seen[1][0] < 60 - 12 and 10 + 12 <= seen[1][1] < 110 - 12
    x, y = seen[0]
    assert x >= 100 + 12 and not (40 - 12 < y < 80 + 12 and x < 130 + 12)  # clear of the fibre
    # nothing is named in the scale bar's corner: body 1 is named above it
    bar = (0.0, 0.5, 0.5, 1.0)  # the lower left quarter, pixels x < 80, y >= 60
    x, y = dict(label_points(picture, 3, keep_out=bar))[1]
    assert 5 + 12 <= x < 60 - 12 and 10 + 12 <= y <= 60 - 12


@pytest.mark.pictures
def test_the_id_picture_holds_each_bone_in_its_flat_colour(pictured):
    from fibrewrap.results.outputs import _bones, _frames
    from fibrewrap.results.render import Renderer, framing, id_colour, label_points

    scene, _, summary = pictured
    run = _run_of(scene, summary)
    frames = _frames(run, derive(run))
    centre, half = framing(frames)
    renderer = Renderer((200, 200), centre, half, _bones(run), multi_samples=1)
    try:
        renderer.draw_ids(frames[0])
        picture = renderer.shot(run.views[0])
        renderer.draw(frames[0])
        shaded = renderer.shot(run.views[0])
    finally:
        renderer.close()
    ball = np.rint(np.array(id_colour(0)) * 255)
    assert (np.abs(picture - ball).max(axis=2) == 0).sum() > 1000  # exact: unlit, unblended
    assert [b for b, _ in label_points(picture, 2)] == [0]  # the ball is named; the post far
    assert not (np.abs(shaded - ball).max(axis=2) == 0).any()  # shaded again afterwards


def test_no_animation_skips_it_and_says_so(tmp_path, capsys):
    scene = write_scene(tmp_path, steps=2)
    assert main(["run", str(scene), "--out", str(tmp_path / "out"), "--no-animation"]) == 0
    captured = capsys.readouterr()
    assert not (tmp_path / "out" / "animation.mp4").exists()
    timing = [ln for ln in captured.out.splitlines() if ln.startswith("time: ")]
    assert len(timing) == 1 and "no animation" in timing[0] and "report" in timing[0]
    assert main(["run", str(scene), "--out", str(tmp_path / "q"), "--quiet"]) == 0
    assert "time:" not in capsys.readouterr().out


def test_without_rendering_the_run_draws_its_figure_with_matplotlib(tmp_path, capsys, monkeypatch):
    from fibrewrap.results import render

    scene = write_scene(tmp_path, steps=2)
    run_scene(scene, tmp_path / "off", quiet=True)  # FIBREWRAP_PICTURES=0: asked, not said
    assert capsys.readouterr().err == ""
    # no OpenGL here: one line says so
    monkeypatch.delenv(PICTURES_SWITCH)
    monkeypatch.setattr(render, "_probes", {"answer": "VTK cannot render off screen here"})
    summary = run_scene(scene, tmp_path / "out", quiet=True)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no rendered pictures: VTK cannot render" in err[0]
    assert (tmp_path / "out" / "figure.png").stat().st_size > 10_000
    assert not (tmp_path / "out" / "pictures").exists()
    assert "animation" not in summary.timings and "pictures" in summary.timings
    page = (tmp_path / "out" / "report.html").read_text()
    assert "no rendered pictures: VTK cannot render" in page and "fibrewrap-canvas" in page


@pytest.mark.pictures
def test_a_rendering_that_fails_leaves_the_earlier_results_whole(pictured, tmp_path, monkeypatch):
    from fibrewrap.results import pictures
    from test_runs import fingerprint

    scene, done, _ = pictured
    out = tmp_path / "out"
    shutil.copytree(done, out)
    before = fingerprint(out)

    def broken(*args, **kwargs):
        raise KeyboardInterrupt  # Ctrl-C while the pictures are drawn

    monkeypatch.setattr(pictures, "render_panels", broken)
    with pytest.raises(KeyboardInterrupt):
        run_scene(scene, out, quiet=True)
    assert fingerprint(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.lock", "out"]


def test_a_resume_deletes_the_pictures_first(tmp_path):
    (tmp_path / "pictures").mkdir()
    (tmp_path / "pictures" / "medial_fibres.png").write_bytes(b"png")
    for name in ("animation.mp4", "animation.gif", "report.html"):
        (tmp_path / name).write_bytes(b"x")
    store.remove_summary(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# --- ParaView -------------------------------------------------------------------------------

FAKE_PARAVIEW = """
import json, os, sys
calls = []
class Proxy:
    def __init__(self, name, **kw):
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "props", dict(kw))
        calls.append([name, {k: str(v) for k, v in kw.items()}])
    def __setattr__(self, key, value):
        self.props[key] = value
        calls.append([self.name + "." + key, str(value)])
    def __getattr__(self, key):
        return lambda *a, **k: calls.append([self.name + "." + key, [str(x) for x in a]])
def _maker(name):
    def make(*a, **kw):
        if name == "PVDReader":
            assert os.path.isfile(kw["FileName"]), kw["FileName"]
        return Proxy(name, **kw)
    return make
for _n in ("GetActiveViewOrCreate", "GetAnimationScene", "GetColorTransferFunction",
           "PVDReader", "Render", "SaveScreenshot", "Show", "Threshold", "Tube"):
    globals()[_n] = _maker(_n)
import atexit
atexit.register(lambda: json.dump(calls, open(os.environ["CALLS"], "w")))
"""


def test_the_paraview_script_opens_the_series_with_its_arrays(tmp_path):
    scene = write_scene(tmp_path, steps=2)
    run_scene(scene, tmp_path / "out", quiet=True, animation=False)
    script = tmp_path / "out" / "vtk" / "open_in_paraview.py"
    fake = tmp_path / "fake" / "paraview"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "simple.py").write_text(FAKE_PARAVIEW)
    env = {**os.environ, "PYTHONPATH": str(fake.parent), "CALLS": str(tmp_path / "calls.json")}
    proc = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    calls = json.loads((tmp_path / "calls.json").read_text())
    used = {c[1] for c in calls if c[0].endswith(".Scalars") or c[0].endswith("ColorArrayName")}
    arrays = {eval(u)[1] for u in used}  # ["POINTS", NAME]
    # every array the script colours or filters by is in the series' files
    vtp = next((tmp_path / "out" / "vtk").glob("step_*.vtp")).read_bytes()
    head = vtp[: vtp.index(b"<AppendedData")].decode("ascii")  # then raw binary
    names = set(re.findall(r'<DataArray[^>]* Name="([^"]+)"', head))
    assert arrays == {"body", "fibre", "radius", "tension"} and arrays <= names


@pytest.mark.skipif(shutil.which("pvpython") is None, reason="ParaView (pvpython) not installed")
def test_the_paraview_script_runs_in_paraview(tmp_path):
    scene = write_scene(tmp_path, steps=2)
    run_scene(scene, tmp_path / "out", quiet=True, animation=False)
    script = tmp_path / "out" / "vtk" / "open_in_paraview.py"
    shot = tmp_path / "paraview.png"
    subprocess.run(["pvpython", str(script), "--screenshot", str(shot)], check=True, timeout=300)
    assert np.asarray(Image.open(shot).convert("RGB")).std() > 5


# --- the report in a real browser -----------------------------------------------------------

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
SOFTWARE_GL = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
"""WebGL without a GPU: Chromium's SwiftShader (headless machines, CI)."""


def _canvas(page) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(page.locator("#fibrewrap-canvas").screenshot())))


@pytest.mark.pictures
@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (.ci/run installs it)")
def test_the_report_works_in_a_browser(pictured, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api")
    _, out, _ = pictured
    report = out / "report.html"
    assert report.stat().st_size < 10_000_000
    problems = []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=SOFTWARE_GL)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.on("console", lambda m: m.type == "error" and problems.append(m.text))
        page.on("pageerror", lambda e: problems.append(str(e)))
        page.on("requestfailed", lambda r: problems.append(f"request {r.url}"))
        page.goto(report.as_uri())
        page.wait_for_selector("#fibrewrap-viewer[data-state=drawn]", timeout=30_000)
        first = _canvas(page)
        # drawn, not blank: bones, fibres and white around them
        assert first.std() > 10 and (first[:, :, :3] < 200).any(axis=2).mean() > 0.01
        page.locator("#fibrewrap-step").fill(str(STEPS - 1))
        page.wait_for_selector(f"#fibrewrap-viewer[data-step='{STEPS - 1}']", timeout=10_000)
        last = _canvas(page)
        assert np.abs(first.astype(int) - last).mean() > 0.2  # the slider moved the picture
        assert f"step {STEPS - 1}" in page.locator("#fibrewrap-caption").inner_text()
        page.locator("#fibrewrap-canvas").screenshot(path=str(tmp_path / "report_3d.png"))
        page.screenshot(path=str(tmp_path / "report.png"), full_page=False)
        browser.close()
    assert problems == []
    assert (tmp_path / "report_3d.png").stat().st_size > 1000
