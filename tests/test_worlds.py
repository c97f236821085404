"""BARN worlds: loader and schema, conversions, the CA generator, plots and commands."""

import argparse
import math

import numpy as np
import pytest

from lflh_drake.worlds import barn, generator
from lflh_drake.worlds.barn import (
    World,
    WorldFileError,
    barn_challenge_cell_to_world,
    barn_challenge_optimal_time,
    cell_to_world,
    load_world_set,
    save_world_set,
    world_to_cell,
)
from lflh_drake.worlds.commands import add_worlds_parser
from lflh_drake.worlds.plotting import plot_world


@pytest.fixture(scope="module")
def bundled():
    return load_world_set()


@pytest.fixture(scope="module")
def generated():
    return generator.generate_world_set(4, fill_percent=0.2, smoothing_passes=3, seed=11)


def _parse(argv):
    parser = argparse.ArgumentParser(prog="lflh")
    add_worlds_parser(parser.add_subparsers(dest="verb", required=True))
    return parser.parse_args(argv)


# --------------------------------------------------------------------------- loading


def test_bundled_set_has_300_worlds_with_the_documented_shapes(bundled):
    assert len(bundled) == 300
    assert bundled.grids.shape == (300, 30, 30) and bundled.grids.dtype == np.uint8
    assert bundled.cspace.shape == (300, 30, 30)
    assert bundled.paths.shape == (300, 47, 2) and bundled.paths.dtype == np.int64
    assert bundled.path_lengths.shape == (300,)
    assert bundled.metrics.shape == (300, 5)
    assert bundled.optimal_time.shape == (300,)
    assert bundled.cylinders_xy.shape[1] == 2
    assert bundled.cylinder_offsets.shape == (301,)
    assert bundled.cylinder_radius == 0.075
    np.testing.assert_allclose(bundled.start, [-2.25, 3.0, math.pi / 2])
    np.testing.assert_allclose(bundled.goal, [-2.25, 13.0])
    assert bundled.goal_tolerance == 1.0


def test_world_set_arrays_are_read_only(bundled):
    with pytest.raises(ValueError, match="read-only"):
        bundled.grids[0, 0, 0] = 0


def test_world_view_holds_its_own_slice_of_the_set(bundled):
    world = bundled[7]
    first, last = bundled.cylinder_offsets[7], bundled.cylinder_offsets[8]
    np.testing.assert_array_equal(world.cylinders_xy, bundled.cylinders_xy[first:last])
    np.testing.assert_array_equal(world.grid, bundled.grids[7])
    assert world.path_cells.shape == (bundled.path_lengths[7], 2)
    assert (world.path_cells >= 0).all()  # the -1 padding is cut off
    np.testing.assert_array_equal(world.path_cells[0], world.path_cells[1])  # BARN duplicate
    np.testing.assert_allclose(world.path_xy, cell_to_world(world.path_cells))
    assert world.optimal_time == bundled.optimal_time[7]
    assert bundled.world(7).index == 7


@pytest.mark.parametrize("index", [300, -1])
def test_index_out_of_range_names_the_valid_range(bundled, index):
    with pytest.raises(IndexError, match=r"valid indices 0\.\.299"):
        bundled[index]


def _write_broken(tmp_path, bundled, mutate):
    arrays = dict(bundled.arrays())
    mutate(arrays)
    path = tmp_path / "broken.npz"
    np.savez(path, **arrays)
    return path


def _set_offset(arrays, position, value):
    offsets = arrays["cylinder_offsets"].copy()
    offsets[position] = value
    arrays["cylinder_offsets"] = offsets


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda a: a.pop("paths"), r"missing key\(s\) \['paths'\]"),
        (
            lambda a: a.update(grids=a["grids"][:, :, :29]),
            r"'grids'.*\(N, 30, 30\).*\(300, 30, 29\)",
        ),
        (lambda a: a.update(grids=a["grids"].astype(float)), r"'grids'.*dtype 0/1"),
        (lambda a: a.update(paths=a["paths"][..., :1]), r"'paths'.*\(N, P, 2\) = \(300, P, 2\)"),
        (
            lambda a: a.update(cylinder_offsets=a["cylinder_offsets"][:-1]),
            r"'cylinder_offsets'.*\(N\+1,\) = \(301,\).*\(300,\)",
        ),
        (lambda a: _set_offset(a, -1, 5), r"'cylinder_offsets'.*from 0 to len\(cylinders_xy\)"),
        (lambda a: _set_offset(a, 5, 0), r"'cylinder_offsets'.*non-decreasing"),
        (
            lambda a: a.update(path_lengths=a["path_lengths"] + 47),
            r"'path_lengths'.*<= paths.shape\[1\] = 47",
        ),
        (lambda a: a.update(paths=a["paths"] * 2), r"'paths'.*outside the 30 x 30 grid"),
        (lambda a: a.update(cylinder_radius=np.float64(-1.0)), r"'cylinder_radius'.*> 0"),
    ],
    ids=[
        "missing-key",
        "grid-shape",
        "grid-dtype",
        "path-shape",
        "offsets-shape",
        "offsets-end",
        "offsets-decrease",
        "path-length",
        "path-outside",
        "radius",
    ],
)
def test_broken_file_names_the_file_the_key_and_the_expected_shape(
    tmp_path, bundled, mutate, message
):
    path = _write_broken(tmp_path, bundled, mutate)
    with pytest.raises(WorldFileError, match=message) as error:
        load_world_set(path)
    assert str(error.value).startswith(str(path))


def test_optional_keys_may_be_absent(tmp_path, bundled):
    path = _write_broken(tmp_path, bundled, lambda a: (a.pop("metrics"), a.pop("cspace")))
    world_set = load_world_set(path)
    assert world_set.metrics is None and world_set[0].metrics is None
    assert world_set.cspace is None and world_set[0].cspace is None


def test_missing_or_unreadable_file_is_a_world_file_error(tmp_path):
    with pytest.raises(WorldFileError, match="no such worlds file"):
        load_world_set(tmp_path / "absent.npz")
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip archive at all")
    with pytest.raises(WorldFileError, match="garbage.npz"):
        load_world_set(garbage)


def test_save_then_load_round_trips(tmp_path, generated):
    path = tmp_path / "worlds.npz"
    save_world_set(path, generated)
    loaded = load_world_set(path)
    assert loaded.source == str(path)
    for key, value in generated.arrays().items():
        np.testing.assert_array_equal(getattr(loaded, key), value, err_msg=key)


# --------------------------------------------------------------------------- conventions


def test_cell_to_world_matches_hand_values():
    np.testing.assert_allclose(cell_to_world([0, 0]), [-4.425, 5.175])
    np.testing.assert_allclose(
        cell_to_world([[29, 29], [10, 20]]), [[-0.075, 9.525], [-2.925, 8.175]]
    )
    np.testing.assert_allclose(barn_challenge_cell_to_world([0, 0]), [-4.575, 5.075])
    np.testing.assert_allclose(barn_challenge_cell_to_world([10, 20]), [-3.075, 8.075])


def test_world_to_cell_finds_the_containing_cell():
    # Just inside the field's corners, and a cell centre.
    points = [[-4.4999, 5.1001], [-0.0001, 9.5999], [-2.925, 8.175]]
    np.testing.assert_array_equal(world_to_cell(points), [[0, 0], [29, 29], [10, 20]])
    cells = np.array([[3, 4], [17, 0], [29, 12]])
    np.testing.assert_array_equal(world_to_cell(cell_to_world(cells)), cells)


def test_conversions_reject_points_without_two_coordinates():
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        cell_to_world([1, 2, 3])


def test_optimal_time_by_hand_and_for_every_bundled_world(bundled):
    # start (-2.25, 3) -> cell (15, 0) at (-2.325, 5.075) -> goal (-2.25, 13), at 2 m/s.
    by_hand = (math.hypot(0.075, 2.075) + math.hypot(0.075, 7.925)) / 2.0
    assert barn_challenge_optimal_time([[15, 0], [15, 0]]) == pytest.approx(by_hand)
    recomputed = [barn_challenge_optimal_time(world.path_cells) for world in bundled]
    np.testing.assert_allclose(recomputed, bundled.optimal_time, rtol=0, atol=1e-12)


def test_challenge_task_is_the_files_task(bundled):
    start_pose, goal_xy = bundled[0].challenge_start_goal()
    np.testing.assert_allclose(start_pose, bundled.start)
    np.testing.assert_allclose(goal_xy, bundled.goal)


def test_paper_task_is_behind_the_first_and_past_the_last_path_cell(bundled):
    # World 0's path runs from cell (26, 0) to (18, 29).
    start_pose, goal_xy = bundled[0].paper_start_goal()
    np.testing.assert_allclose(start_pose, [-4.425 + 0.15 * 26, 5.175 - 1.0, math.pi / 2])
    np.testing.assert_allclose(goal_xy, [-4.425 + 0.15 * 18, 5.175 + 0.15 * 29 + 0.3])
    # A path starting at r = 3 (x = -3.975) has its start clipped to x = -3.9.
    index = int(np.flatnonzero(bundled.paths[:, 0, 0] == 3)[0])
    assert bundled[index].paper_start_goal().start_pose[0] == pytest.approx(-3.9)


def test_bundled_cspace_is_the_grid_dilated_by_a_5x5_block(bundled):
    for world in bundled:
        np.testing.assert_array_equal(generator.dilate_to_cspace(world.grid), world.cspace)


def test_bundled_worlds_pass_the_connectivity_check(bundled):
    assert all(generator.is_connected(world.cspace) for world in bundled)


def test_bundled_cylinders_are_start_box_then_non_interior_occupied_cells(bundled):
    box = cell_to_world(generator.start_box_cells())
    assert box.shape == (96, 2)
    assert (box[:, 1] < barn.FIELD_Y_RANGE[0]).all()  # all behind the field
    for world in bundled:
        np.testing.assert_allclose(generator.world_cylinders_xy(world.grid), world.cylinders_xy)


def test_bundled_metrics_are_reproduced(bundled):
    for index in (0, 111, 299):
        world = bundled[index]
        np.testing.assert_allclose(
            generator.difficulty_metrics(world.cspace, world.path_cells), world.metrics, atol=1e-12
        )


# --------------------------------------------------------------------------- the automaton


def test_random_fill_has_the_requested_rate_and_wall_rows():
    rng = np.random.default_rng(5)
    grids = np.stack([generator.random_fill(rng, 0.25) for _ in range(50)])
    assert (grids[:, [0, -1], :] == 1).all()
    # 42,000 interior cells: the binomial standard deviation is 0.002.
    assert grids[:, 1:-1, :].mean() == pytest.approx(0.25, abs=0.01)


def test_off_map_counts_as_filled_across_rows_and_free_across_columns():
    counts = generator.filled_neighbour_counts(np.zeros((4, 5), dtype=np.uint8))
    expected = np.zeros((4, 5), dtype=np.int64)
    expected[[0, -1], :] = 3  # the three off-map neighbours beyond the row edge
    np.testing.assert_array_equal(counts, expected)


def test_smoothing_rule_by_hand():
    grid = np.zeros((7, 7), dtype=np.uint8)
    grid[[0, -1], :] = 1
    grid[3, 1] = 1  # isolated: 0 filled neighbours -> free
    grid[2, 4:7] = grid[3, 4] = grid[3, 6] = 1  # (3, 5) has 5 filled neighbours -> filled
    smoothed = generator.smooth(grid)
    assert smoothed[3, 1] == 0
    assert smoothed[3, 5] == 1
    assert (smoothed[[0, -1], :] == 1).all()  # walls survive
    assert smoothed[2, 4] == 1  # 3 filled neighbours: unchanged


def test_dilation_blocks_a_5x5_square_around_an_obstacle():
    grid = np.zeros((9, 9), dtype=np.uint8)
    grid[4, 4] = 1
    expected = np.zeros((9, 9), dtype=np.uint8)
    expected[2:7, 2:7] = 1
    np.testing.assert_array_equal(generator.dilate_to_cspace(grid), expected)


def test_connectivity_is_four_connected_free_space_across_columns():
    cspace = np.zeros((6, 6), dtype=np.uint8)
    assert generator.is_connected(cspace)
    cspace[:, 3] = 1
    assert not generator.is_connected(cspace)
    diagonal_only = np.ones((2, 2), dtype=np.uint8)
    diagonal_only[0, 0] = diagonal_only[1, 1] = 0
    assert not generator.is_connected(diagonal_only)


def test_hollow_interiors_get_no_cylinder():
    grid = np.zeros((6, 6), dtype=np.uint8)
    grid[1:4, 1:4] = 1  # (2, 2) is surrounded
    grid[4:6, 4:6] = 1  # a block at the map edge: off-map is free, so all four get one
    cells = {tuple(cell) for cell in generator.field_cylinder_cells(grid)}
    assert (2, 2) not in cells
    assert len(cells) == 8 + 4


def test_obstacle_clearance_by_hand():
    cspace = np.zeros((3, 3), dtype=np.uint8)
    cspace[0, 0] = 1
    clearance = generator.obstacle_clearance(cspace)
    assert clearance[0, 0] == 0 and clearance[2, 2] == pytest.approx(math.sqrt(8))


def test_reference_path_in_open_space_is_the_straight_line():
    path = generator.plan_reference_path(np.zeros((10, 10), np.uint8), (5, 0), (5, 9))
    np.testing.assert_array_equal(path, [[5, c] for c in range(10)])


def test_reference_path_never_squeezes_between_diagonal_obstacles():
    cspace = np.array([[0, 1], [1, 0]], dtype=np.uint8)
    assert generator.plan_reference_path(cspace, (0, 0), (1, 1)) is None


def test_reference_path_never_turns_more_than_45_degrees():
    # A ring round a blocked centre: going round needs a 90 degree turn at some corner.
    ring = np.zeros((3, 3), dtype=np.uint8)
    ring[1, 0] = ring[1, 1] = 1
    regions = generator.free_regions(ring)
    assert regions[0, 0] == regions[2, 0] != 0  # 4-connected all the same
    assert generator.plan_reference_path(ring, (0, 0), (2, 0)) is None


def test_shortest_path_is_never_longer_than_barns_own(bundled):
    # BARN's paths obey the same move rules, so the optimum can only match or beat them.
    def length(cells):
        return np.linalg.norm(np.diff(cells, axis=0), axis=1).sum()

    for world in list(bundled)[::30]:
        ours = generator.plan_reference_path(
            world.cspace, tuple(world.path_cells[0]), tuple(world.path_cells[-1]), 0.0
        )
        assert length(ours) <= length(world.path_cells) + 1e-9


# --------------------------------------------------------------------------- generated sets


def test_generated_worlds_are_connected_and_follow_the_schema(generated):
    assert len(generated) == 4
    assert generated.paths.shape[1] == generated.path_lengths.max()
    for world in generated:
        assert generator.is_connected(world.cspace)
        np.testing.assert_array_equal(world.cspace, generator.dilate_to_cspace(world.grid))
        assert (world.grid[[0, -1], :] == 1).all()
        np.testing.assert_allclose(world.cylinders_xy, generator.world_cylinders_xy(world.grid))
        assert world.optimal_time == pytest.approx(barn_challenge_optimal_time(world.path_cells))
        np.testing.assert_allclose(
            world.metrics, generator.difficulty_metrics(world.cspace, world.path_cells)
        )


def test_generated_paths_run_edge_to_edge_through_free_cspace(generated):
    for world in generated:
        cells = world.path_cells
        np.testing.assert_array_equal(cells[0], cells[1])  # BARN's duplicated first cell
        assert cells[0, 1] == 0 and cells[-1, 1] == 29
        assert not world.cspace[cells[:, 0], cells[:, 1]].any()
        steps = np.diff(cells[1:], axis=0)
        assert (np.abs(steps).max(axis=1) == 1).all()  # 8-connected, no repeats
        cosines = (steps[:-1] * steps[1:]).sum(axis=1) / (
            np.linalg.norm(steps[:-1], axis=1) * np.linalg.norm(steps[1:], axis=1)
        )
        assert (cosines >= math.cos(math.pi / 4) - 1e-9).all()


def test_generation_is_deterministic_in_the_seed(generated):
    again = generator.generate_world_set(4, fill_percent=0.2, smoothing_passes=3, seed=11)
    for key, value in generated.arrays().items():
        np.testing.assert_array_equal(getattr(again, key), value, err_msg=key)
    prefix = generator.generate_world_set(2, fill_percent=0.2, smoothing_passes=3, seed=11)
    np.testing.assert_array_equal(prefix.grids, generated.grids[:2])
    other = generator.generate_world_set(2, fill_percent=0.2, smoothing_passes=3, seed=12)
    assert not np.array_equal(other.grids, generated.grids[:2])


def test_generation_rejects_bad_parameters():
    with pytest.raises(ValueError, match="fraction in"):
        generator.generate_world_set(1, fill_percent=20, smoothing_passes=3, seed=0)
    with pytest.raises(ValueError, match="no connected world in 3 attempts"):
        generator.generate_world_set(
            1, fill_percent=0.9, smoothing_passes=0, seed=0, max_attempts_per_world=3
        )


# --------------------------------------------------------------------------- plots, commands


def test_worlds_show_writes_a_png(tmp_path, capsys):
    out = tmp_path / "w.png"
    args = _parse(["worlds", "show", "--index", "3", "--out", str(out)])
    assert args.func(args) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert str(out) in capsys.readouterr().out


def test_worlds_show_default_name_and_a_generated_file(tmp_path, monkeypatch, generated):
    save_world_set(tmp_path / "gen.npz", generated)
    monkeypatch.chdir(tmp_path)
    args = _parse(["worlds", "show", "--index", "2", "--worlds", "gen.npz"])
    assert args.func(args) == 0
    assert (tmp_path / "world_002.png").is_file()


def test_worlds_generate_writes_a_loadable_set(tmp_path):
    out = tmp_path / "gen.npz"
    args = _parse(
        ["worlds", "generate", "--n", "2", "--fill", "0.15", "--smoothing", "2"]
        + ["--seed", "3", "--out", str(out)]
    )
    assert args.func(args) == 0
    assert len(load_world_set(out)) == 2


def test_cli_turns_a_bad_index_into_one_line_and_status_2(tmp_path, capsys):
    from lflh_drake.cli import main

    assert main(["worlds", "show", "--index", "300", "--out", str(tmp_path / "x.png")]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "valid indices 0..299" in error


def test_plot_world_draws_every_cylinder(bundled):
    from matplotlib.figure import Figure

    world = bundled[0]
    ax = Figure().add_subplot()
    plot_world(world, ax)
    drawn = sum(len(c.get_paths()) for c in ax.collections)
    assert drawn == len(world.cylinders_xy)


def test_paper_start_is_clipped_off_the_start_box_wall():
    world = World(
        index=0,
        grid=np.zeros((30, 30), np.uint8),
        cspace=None,
        path_cells=np.array([[28, 0], [28, 0], [5, 29]]),
        cylinders_xy=np.zeros((0, 2)),
        cylinder_radius=0.075,
        optimal_time=5.0,
        metrics=None,
        start=np.array([-2.25, 3.0, math.pi / 2]),
        goal=np.array([-2.25, 13.0]),
        goal_tolerance=1.0,
    )
    start_pose, goal_xy = world.paper_start_goal()
    assert start_pose[0] == pytest.approx(-0.5)  # x = -0.225 clipped into the start box
    np.testing.assert_allclose(goal_xy, [-4.425 + 0.75, 9.825])
