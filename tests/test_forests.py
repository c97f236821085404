"""Random forests: the generator's rules and presets, the file schema, queries, the CLI."""

import json
import math
import warnings

import numpy as np
import pytest

from lflh_drake.cli import main
from lflh_drake.forests import (
    FOREST_PRESETS,
    Forest,
    ForestConfig,
    ForestFileError,
    distance_to_obstacles,
    generate_forest,
    load_forest,
    random_free_point,
    resolve_forest,
    save_forest,
)
from lflh_drake.forests.forest import RING_SEGMENTS
from lflh_drake.forests.plotting import ring_footprints, ring_tube_mesh

SMALL = ForestConfig(size=(12.0, 10.0, 3.0), pillars=30, rings=20, start_xy=(-4.0, 0.0))


@pytest.fixture(scope="module")
def forests():
    return {name: generate_forest(name, 3) for name in FOREST_PRESETS}


def _one_pillar_one_ring_forest(**kwargs) -> Forest:
    # Pillar: axis (0, 0), radius 1, z in [-3, 2]. Ring: a circle of radius 1 about
    # (10, 0, 5) in the x-z plane (yaw 0), tube 0.1.
    return Forest(
        pillars=[[0.0, 0.0, 1.0, -3.0, 2.0]],
        rings=[[10.0, 0.0, 5.0, 0.0, 1.0, 1.0, 0.1]],
        bounds=[-20.0, 20.0, -20.0, 20.0, 6.0],
        start=[-10.0, 0.0, 1.0],
        **kwargs,
    )


# --------------------------------------------------------------------------- generator


def test_same_seed_gives_the_same_forest_and_another_seed_another():
    first, again, other = (generate_forest("lflh", s) for s in (5, 5, 6))
    np.testing.assert_array_equal(first.pillars, again.pillars)
    np.testing.assert_array_equal(first.rings, again.rings)
    assert first.settings == again.settings
    assert not np.allclose(first.pillars[:, :2], other.pillars[:, :2])
    assert not np.allclose(first.rings[:, :3], other.rings[:, :3])


@pytest.mark.parametrize("name", sorted(FOREST_PRESETS))
def test_presets_place_every_requested_obstacle(forests, name):
    forest, config = forests[name], FOREST_PRESETS[name]
    assert forest.preset == name and forest.seed == 3
    assert forest.pillars.shape == (config.pillars, 5)
    assert forest.rings.shape == (config.rings, 7)
    assert forest.settings["placed_pillars"] == config.pillars
    assert forest.settings["placed_rings"] == config.rings
    half_x, half_y = config.size[0] / 2, config.size[1] / 2
    np.testing.assert_allclose(forest.bounds, [-half_x, half_x, -half_y, half_y, config.size[2]])


def test_preset_sizes_and_counts_are_the_documented_ones():
    expected = {"ego": ((26, 20, 3), 200, 200), "record": ((60, 60, 3), 900, 900)}
    expected["lflh"] = ((40, 40, 3), 400, 400)
    for name, (size, pillars, rings) in expected.items():
        config = FOREST_PRESETS[name]
        assert (config.size, config.pillars, config.rings) == (size, pillars, rings)
    assert FOREST_PRESETS["ego"].min_distance == 1.0
    assert FOREST_PRESETS["record"].min_distance == 1.2


@pytest.mark.parametrize("name", sorted(FOREST_PRESETS))
def test_pillar_centres_keep_the_minimum_distance(forests, name):
    xy = forests[name].pillars[:, :2]
    gaps = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.diag(np.full(len(xy), np.inf))
    assert gaps.min() >= FOREST_PRESETS[name].min_distance


def test_a_spacing_without_room_places_fewer_pillars_and_says_so():
    # A 4 x 4 m map holds at most ~25 centres 1 m apart: 60 cannot fit.
    config = ForestConfig(
        size=(4.0, 4.0, 3.0), pillars=60, rings=0, start_xy=(1.9, 1.9), start_clearance=0.0
    )
    with pytest.warns(UserWarning, match=r"placed \d+ of 60 pillars"):
        forest = generate_forest(config, 0)
    assert 10 <= len(forest.pillars) < 60
    assert forest.settings["placed_pillars"] == len(forest.pillars)
    assert forest.settings["pillar_draws"] == config.max_attempts_per_pillar * 60
    xy = forest.pillars[:, :2]
    gaps = np.linalg.norm(xy[:, None] - xy[None], axis=2) + np.diag(np.full(len(xy), np.inf))
    assert gaps.min() >= 1.0


def test_room_enough_gives_no_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        generate_forest(SMALL, 0)


@pytest.mark.parametrize("name", sorted(FOREST_PRESETS))
def test_pillar_and_ring_parameters_lie_in_their_ranges(forests, name):
    forest, c = forests[name], FOREST_PRESETS[name]
    x_min, x_max, y_min, y_max, _ = forest.bounds
    pillars, rings = forest.pillars, forest.rings
    for obstacles in (pillars, rings):
        assert (x_min <= obstacles[:, 0]).all() and (obstacles[:, 0] <= x_max).all()
        assert (y_min <= obstacles[:, 1]).all() and (obstacles[:, 1] <= y_max).all()
    low = c.pillar_width[0] * c.pillar_inflation[0] / 2
    high = c.pillar_width[1] * c.pillar_inflation[1] / 2
    assert (low <= pillars[:, 2]).all() and (pillars[:, 2] <= high).all()
    assert (pillars[:, 3] == c.pillar_base_z).all() and c.pillar_base_z < 0.0
    assert (c.pillar_height[0] <= pillars[:, 4]).all()
    assert (pillars[:, 4] <= c.pillar_height[1]).all()
    assert (c.ring_height[0] <= rings[:, 2]).all() and (rings[:, 2] <= c.ring_height[1]).all()
    assert (np.abs(rings[:, 3] - np.pi / 2) <= c.ring_max_yaw).all()
    for column, (low, high) in ((4, c.ring_horizontal_semi_axis), (5, c.ring_vertical_semi_axis)):
        assert (low <= rings[:, column]).all() and (rings[:, column] <= high).all()
    assert (rings[:, 6] == c.ring_tube_radius).all()


def test_pillar_radius_is_width_times_inflation_over_two(forests):
    # E[r] = E[w] E[inf] / 2 = 0.65 * 1.0 / 2 for independent uniforms; a radius drawn
    # as U(low, high) instead would have the same mean but not this spread.
    radius = np.concatenate([forests[n].pillars[:, 2] for n in ("record", "lflh")])
    w_mean, w_var = 0.65, 0.3**2 / 12
    i_mean, i_var = 1.0, 1.0 / 12
    mean = w_mean * i_mean / 2
    variance = ((w_var + w_mean**2) * (i_var + i_mean**2) - (w_mean * i_mean) ** 2) / 4
    standard_error = math.sqrt(variance / len(radius))
    assert abs(radius.mean() - mean) < 4 * standard_error
    assert abs(radius.var() - variance) < 0.15 * variance


@pytest.mark.parametrize("name", sorted(FOREST_PRESETS))
def test_no_pillar_or_ring_within_the_start_clearance(forests, name):
    forest = forests[name]
    clearance = FOREST_PRESETS[name].start_clearance
    start = forest.start[:2]
    pillar_gap = np.hypot(*(forest.pillars[:, :2] - start).T) - forest.pillars[:, 2]
    assert pillar_gap.min() >= clearance
    capsules = forest.obstacles.capsules
    ends = np.vstack([capsules[:, 0:2], capsules[:, 3:5]])
    tube = np.concatenate([capsules[:, 6], capsules[:, 6]])
    assert (np.hypot(*(ends - start).T) - tube).min() >= clearance
    # Along the vertical through the start, only the ground is near.
    heights = np.linspace(0.2, 2.8, 14)
    column = np.column_stack([np.tile(start, (14, 1)), heights])
    assert (distance_to_obstacles(forest, column) >= np.minimum(heights, clearance)).all()


def test_config_rejects_an_inverted_range_by_name():
    with pytest.raises(ValueError, match="pillar_width"):
        ForestConfig(size=(10, 10, 3), pillars=1, rings=1, pillar_width=(0.8, 0.5))
    with pytest.raises(ValueError, match="start_xy"):
        ForestConfig(size=(10, 10, 3), pillars=1, rings=1, start_xy=(6.0, 0.0))


def test_unknown_preset_lists_the_presets():
    with pytest.raises(ValueError, match=r"\['ego', 'lflh', 'record'\]"):
        generate_forest("forest", 0)


# --------------------------------------------------------------------------- geometry


def test_ring_capsules_lie_on_the_ring_ellipse(forests):
    forest = forests["lflh"]
    capsules = forest.obstacles.capsules.reshape(len(forest.rings), RING_SEGMENTS, 7)
    assert forest.obstacles.cylinders.shape == forest.pillars.shape
    assert forest.obstacles.ground_z == 0.0
    ring = forest.rings[:, None, :]
    offset = capsules[:, :, 0:3] - ring[:, :, 0:3]
    u = np.stack([np.cos(ring[..., 3]), np.sin(ring[..., 3])], axis=-1)
    along = (offset[..., :2] * u).sum(axis=-1)
    across = offset[..., 0] * -u[..., 1] + offset[..., 1] * u[..., 0]
    np.testing.assert_allclose(across, 0.0, atol=1e-12)
    np.testing.assert_allclose(
        (along / ring[..., 4]) ** 2 + (offset[..., 2] / ring[..., 5]) ** 2, 1.0, atol=1e-12
    )


def test_ring_footprint_spans_the_horizontal_semi_axis():
    rings = np.array([[1.0, 2.0, 0.7, np.pi / 2, 0.9, 1.1, 0.05]])
    np.testing.assert_allclose(ring_footprints(rings)[0], [[1.0, 1.1], [1.0, 2.9]], atol=1e-12)


def test_ring_tube_mesh_lies_on_the_tube_surface():
    rings = np.array([[1.0, -2.0, 0.75, 1.2, 0.9, 1.15, 0.05]])
    vertices, faces = ring_tube_mesh(rings, segments=24, sides=6)
    assert vertices.shape == (24 * 6, 3) and faces.shape == (2 * 24 * 6, 3)
    assert faces.min() == 0 and faces.max() == len(vertices) - 1
    angle = np.linspace(0.0, 2 * np.pi, 5_000)
    u = np.array([np.cos(1.2), np.sin(1.2), 0.0])
    ellipse = rings[0, :3] + np.outer(0.9 * np.cos(angle), u)
    ellipse[:, 2] += 1.15 * np.sin(angle)
    gaps = np.linalg.norm(vertices[:, None] - ellipse[None], axis=2).min(axis=1)
    np.testing.assert_allclose(gaps, 0.05, atol=1e-3)


def test_distance_to_obstacles_by_hand():
    forest = _one_pillar_one_ring_forest()
    points = [
        [0.0, 0.0, 2.5],  # above the pillar's top: 0.5
        [1.5, 0.0, 2.5],  # off its top edge: hypot(0.5, 0.5)
        [0.0, 3.0, 0.9],  # beside it, nearer the ground: 0.9
        [0.5, 0.0, 1.0],  # inside: 0
        [10.0, 0.0, 5.0],  # the ring's centre: to a chord's middle, less the tube
        [10.0, 2.0, 5.0],  # on the ring's axis, 2 m out: to a chord's middle, less the tube
    ]
    expected = [0.5, math.hypot(0.5, 0.5), 0.9, 0.0, math.cos(math.pi / 24) - 0.1]
    expected.append(math.hypot(2.0, math.cos(math.pi / 24)) - 0.1)
    np.testing.assert_allclose(distance_to_obstacles(forest, points), expected, atol=1e-12)


def test_random_free_points_are_clear_separated_and_reproducible(forests):
    forest = forests["lflh"]
    rng = np.random.default_rng(1)
    previous = forest.start
    for _ in range(10):
        goal = random_free_point(forest, rng, 0.5, away_from=previous, min_separation=20.0)
        assert np.hypot(*(goal[:2] - previous[:2])) >= 20.0
        assert distance_to_obstacles(forest, goal)[0] > 0.5
        assert goal[2] == 1.0
        assert (np.abs(goal[:2]) <= 19.0).all()  # bounds less the 1 m margin
        previous = goal
    first = random_free_point(forest, np.random.default_rng(7), 0.5, height=(0.8, 1.5))
    again = random_free_point(forest, np.random.default_rng(7), 0.5, height=(0.8, 1.5))
    np.testing.assert_array_equal(first, again)
    assert 0.8 <= first[2] <= 1.5


def test_random_free_point_gives_up_with_a_clear_error(forests):
    with pytest.raises(ValueError, match="no point clear by 5"):
        random_free_point(forests["ego"], np.random.default_rng(0), 5.0, max_attempts=200)


# --------------------------------------------------------------------------- files


def test_save_load_round_trip(tmp_path, forests):
    forest = forests["ego"]
    path = tmp_path / "forest.npz"
    save_forest(path, forest)
    loaded = load_forest(path)
    for key in ("pillars", "rings", "bounds", "start"):
        np.testing.assert_array_equal(getattr(loaded, key), getattr(forest, key))
        assert not getattr(loaded, key).flags.writeable
    assert (loaded.preset, loaded.seed, loaded.ground_z) == ("ego", 3, 0.0)
    assert loaded.settings == json.loads(json.dumps(forest.settings))
    assert ForestConfig.from_dict(loaded.settings["config"]) == FOREST_PRESETS["ego"]
    assert loaded.source == str(path)
    np.testing.assert_array_equal(loaded.obstacles.capsules, forest.obstacles.capsules)


def _write_modified(tmp_path, forest, **changes):
    path = tmp_path / "forest.npz"
    save_forest(path, forest)
    with np.load(path) as archive:
        arrays = dict(archive)
    for key, value in changes.items():
        if value is None:
            del arrays[key]
        else:
            arrays[key] = value
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"rings": None}, r"missing key\(s\) \['rings'\]"),
        ({"pillars": np.zeros((3, 4))}, r"key 'pillars': expected shape \(N, 5\) real"),
        ({"start": np.zeros(2)}, r"key 'start': expected shape \(3,\)"),
        ({"seed": np.float64(1.5)}, r"key 'seed': expected shape \(\) integer, got dtype"),
        ({"bounds": np.array([1.0, 0.0, 0.0, 1.0, 3.0])}, r"key 'bounds'.*x_min < x_max"),
        ({"pillars": np.array([[0.0, 0.0, -1.0, -3.0, 2.0]])}, r"key 'pillars': row 0"),
        ({"rings": np.full((1, 7), np.nan)}, r"key 'rings': has NaN"),
        ({"settings": np.array("[1, 2]")}, r"key 'settings': expected a JSON object"),
    ],
)
def test_malformed_files_name_the_key(tmp_path, changes, message):
    path = _write_modified(tmp_path, _one_pillar_one_ring_forest(), **changes)
    with pytest.raises(ForestFileError, match=message) as error:
        load_forest(path)
    assert str(path) in str(error.value)


@pytest.mark.parametrize("content", [b"not a forest\n", b"\x93NUMPY garbage"])
def test_a_file_that_is_not_an_npz_gets_our_message(tmp_path, content):
    path = tmp_path / "forest.npz"
    path.write_bytes(content)
    with pytest.raises(ForestFileError, match=r"not an \.npz forest file"):
        load_forest(path)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(ForestFileError, match="no such forest file"):
        load_forest(tmp_path / "absent.npz")


def test_resolve_forest_takes_a_preset_or_a_path(tmp_path):
    generated = resolve_forest("ego", 4)
    np.testing.assert_array_equal(generated.pillars, generate_forest("ego", 4).pillars)
    path = tmp_path / "mine.npz"
    save_forest(path, generated)
    assert resolve_forest(path, 99).source == str(path)
    with pytest.raises(ValueError, match="expected a preset"):
        resolve_forest("forrest", 0)


# --------------------------------------------------------------------------- CLI


def test_cli_generate_and_show_write_their_files(tmp_path, capsys):
    forest_path, png, html = tmp_path / "f.npz", tmp_path / "f.png", tmp_path / "f.html"
    argv = ["forests", "generate", "--preset", "ego", "--seed", "2", "--out", str(forest_path)]
    assert main(argv) == 0
    assert "200 pillars, 200 rings" in capsys.readouterr().out
    np.testing.assert_array_equal(load_forest(forest_path).rings, generate_forest("ego", 2).rings)
    argv = ["forests", "show", "--forest", str(forest_path), "--out", str(png), "--html", str(html)]
    assert main(argv) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<html" in html.read_text()[:2000].lower()


def test_cli_bad_forest_file_exits_2_naming_it(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_text("hello")
    assert main(["forests", "show", "--forest", str(bad), "--out", str(tmp_path / "x.png")]) == 2
    error = capsys.readouterr().err
    assert "lflh forests: error:" in error and str(bad) in error
    assert not (tmp_path / "x.png").exists()
