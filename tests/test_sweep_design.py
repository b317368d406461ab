"""Sweep designs: sampling (random, latin hypercube, grid), scene fields by path, sample scenes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ndtr

pytest.importorskip("tomli_w")

from fibrewrap.scene import load_bodies, load_scene  # noqa: E402
from fibrewrap.simulate import rest_lengths  # noqa: E402
from fibrewrap.sweeps import load_design  # noqa: E402
from fibrewrap.sweeps.fields import resolve  # noqa: E402
from fibrewrap.sweeps.scenes import load_sample, read_scene_tables, write_sample  # noqa: E402
from test_simulate import SCENE, make_scene  # noqa: E402


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("design")
    scene = load_scene(make_scene(tmp, steps=3))
    return scene, read_scene_tables(scene.path), load_bodies(scene)


def design(base, table: dict):
    scene, data, loaded = base
    return load_design(table, scene, data, loaded)


def _vary(path: str, **kw) -> dict:
    return {"path": path, **kw}


def test_latin_hypercube_puts_one_sample_in_each_stratum(base):
    d = design(base, {"samples": 50, "seed": 3, "method": "latin-hypercube", "vary": [
        _vary("fibre.over.radius", distribution="uniform", low=0.5, high=0.7),
        _vary("fibre.over.material.B", distribution="normal", sd=2.0),
    ]})  # fmt: skip
    x = d.draw()
    assert x.shape == (50, 2) and d.columns == ["fibre.over.radius", "fibre.over.material.B"]
    strata_u = np.floor((x[:, 0] - 0.5) / 0.2 * 50).astype(int)
    strata_n = np.floor(ndtr((x[:, 1] - 20.0) / 2.0) * 50).astype(int)
    assert sorted(strata_u) == list(range(50)) and sorted(strata_n) == list(range(50))
    np.testing.assert_array_equal(d.draw(), x)  # the same seed, the same samples
    other = design(base, {"samples": 50, "seed": 4, "method": "latin-hypercube",
                          "vary": [_vary("fibre.over.radius", distribution="uniform", low=0.5,
                                         high=0.7)]})  # fmt: skip
    assert not np.array_equal(other.draw()[:, 0], x[:, 0])


def test_random_normal_has_its_mean_and_sd_per_axis(base):
    scene = base[0]
    d = design(base, {"samples": 4000, "seed": 0, "vary": [
        _vary("fibre.beside.origin.point", distribution="normal", sd=[1.0, 0.5, 0.0]),
    ]})  # fmt: skip
    x = d.draw()
    n = len(x)
    mean = scene.fibres[1].origin_point
    assert np.all(np.abs(x.mean(axis=0) - mean) <= 4 * np.array([1.0, 0.5, 1e-12]) / np.sqrt(n))
    np.testing.assert_allclose(x.std(axis=0)[:2], [1.0, 0.5], rtol=0.05)
    assert np.all(x[:, 2] == mean[2])  # sd 0 on z: the scene's value


def test_grid_is_the_product_first_parameter_slowest(base):
    d = design(base, {"method": "grid", "vary": [
        _vary("fibre.over.material.A", values=[1.0, 2.0]),
        _vary("fibre.beside.origin.point", apply="add", values=[0.0, [0.0, 0.5, 0.0], 1.0]),
    ]})  # fmt: skip
    assert d.samples == 6
    x = d.draw()
    np.testing.assert_array_equal(x[:, 0], [1, 1, 1, 2, 2, 2])
    np.testing.assert_array_equal(x[1, 1:], [0.0, 0.5, 0.0])
    np.testing.assert_array_equal(x[2, 1:], [1.0, 1.0, 1.0])
    origin = base[0].fibres[1].origin_point
    np.testing.assert_array_equal(d.recorded(x)[2, 1:], origin + 1.0)  # one field: its value


def test_shared_add_records_the_offset_and_moves_every_field(base):
    scene = base[0]
    d = design(base, {"samples": 3, "vary": [
        _vary("fibre.*.insertion.point", distribution="normal", sd=0.3, apply="add", shared=True),
    ]})  # fmt: skip
    assert d.columns == [f"fibre.*.insertion.point.{a}" for a in "xyz"]
    x = d.draw()
    np.testing.assert_array_equal(d.recorded(x), x)  # shared: the drawn offset itself
    for (target, value), f in zip(d.assignments(x[1]), scene.fibres, strict=True):
        np.testing.assert_array_equal(value, f.insertion_point + x[1])
        assert target.name == f"fibre.{f.name}.insertion.point"


def test_fields_by_path(base):
    scene, data, _ = base
    targets, name = resolve("fibre.*.material.B", scene, data)
    assert name == "*" and [t.name for t in targets] == ["fibre.over.material.B"]  # funk only
    (rest,), _ = resolve("fibre.beside.rest_length", scene, data)
    assert rest.value[0] == pytest.approx(rest_lengths(scene)[1])  # from its reference strain
    (tol,), _ = resolve("solver.tolerance", scene, data)
    assert tol.value[0] == 1e-8
    (t,), _ = resolve("body.ball.placement.rotation", scene, data)
    np.testing.assert_array_equal(t.value, [0, 0, 0])
    for path, expected in [
        ("fibre.over.spheres", "leaves the sphere trees"),
        ("body.ball.mesh", "leaves the sphere trees"),
        ("fibre.nope.radius", "over, beside, or *"),
        ("motion.file", "fibre., body. or solver."),
        ("body.ball.sphere.colour", "sphere.radius"),
    ]:
        with pytest.raises(ValueError, match=expected):
            resolve(path, scene, data)


def test_names_with_dots_and_a_placement_of_16_numbers(tmp_path):
    text = SCENE.replace('name = "over"', 'name = "Ti.Ca"').replace(
        'name = "beside"', 'name = "Ti"'
    )
    text = text.replace('radius = 2.0 }', 'radius = 2.0 }\nplacement = [1.0, 0, 0, 0, 0, 1.0, 0, '
                        '0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]')  # fmt: skip
    make_scene(tmp_path, steps=2)
    (tmp_path / "scene.toml").write_text(text)
    scene = load_scene(tmp_path / "scene.toml")
    data = read_scene_tables(scene.path)
    assert resolve("fibre.Ti.Ca.radius", scene, data)[0][0].index == 0
    assert resolve("fibre.Ti.radius", scene, data)[0][0].index == 1
    with pytest.raises(ValueError, match="gives 16 numbers"):
        resolve("body.post.placement.translation", scene, data)


def test_a_sample_scene_is_the_scene_with_its_values(base, tmp_path):
    """A rest length set replaces the reference strain; a placement moves the body's frame."""
    scene, data, loaded = base
    d = design(base, {"method": "grid", "vary": [
        _vary("fibre.beside.rest_length", apply="multiply", values=[1.1]),
        _vary("body.post.placement.translation", values=[[0.0, 0.25, 0.0]]),
    ]})  # fmt: skip
    path = tmp_path / "sample.toml"
    write_sample(path, data, scene.path.parent, d.assignments(d.draw()[0]), "a test")
    sample = load_sample(path, loaded)
    assert path.read_text().startswith("# a test\n")
    assert sample.fibres[1].rest_length == pytest.approx(1.1 * rest_lengths(scene)[1], rel=1e-15)
    assert sample.fibres[1].reference_strain is None
    np.testing.assert_array_equal(sample.body_pose(0, 1)[:3, 3], [0.0, 0.25, 0.0])
    np.testing.assert_array_equal(sample.motion.poses, scene.motion.poses)
    assert sample.fibres[0].material == scene.fibres[0].material
    assert sample.digest != scene.digest


def test_the_digest_follows_the_design(base):
    a = {"samples": 2, "vary": [_vary("fibre.over.radius", distribution="normal", sd=0.01)]}
    b = {**a, "seed": 1}
    assert design(base, a).digest == design(base, dict(a)).digest != design(base, b).digest


def test_a_spline_fibre_varies_its_force_scale_not_its_points(tmp_path):
    # OpenSim's old Ligament imported as law = "spline": its pcsa_force (force_scale) is a
    # field of a sweep; the curve's points are not
    text = SCENE.replace(
        'material = { law = "blankevoort", stiffness = 50.0 }',
        'material = { law = "spline", x = [1.0, 1.1, 1.5, 2.0], y = [0.0, 0.3, 1.5, 3.0], '
        "force_scale = 80.0 }",
    )
    make_scene(tmp_path, steps=2)
    (tmp_path / "scene.toml").write_text(text)
    scene = load_scene(tmp_path / "scene.toml")
    data = read_scene_tables(scene.path)
    (t,), _ = resolve("fibre.beside.material.force_scale", scene, data)
    assert t.value[0] == 80.0
    with pytest.raises(ValueError, match="material.force_scale"):
        resolve("fibre.beside.material.x", scene, data)
    d = load_design({"method": "grid", "vary": [
        _vary("fibre.beside.material.force_scale", values=[120.0])]}, scene, data,
        load_bodies(scene))  # fmt: skip
    path = tmp_path / "sample.toml"
    write_sample(path, data, scene.path.parent, d.assignments(d.draw()[0]), "spline")
    sample = load_sample(path, load_bodies(scene))
    assert sample.fibres[1].material.force_scale == 120.0
    assert sample.fibres[1].material.x == scene.fibres[1].material.x
