"""The bundled tuning worlds, world grids, world sets by name, and non-npz world files."""

import pickle
import shlex
from pathlib import Path

import numpy as np
import pytest

from lflh_drake.cli import build_parser, main
from lflh_drake.worlds import generator
from lflh_drake.worlds.barn import (
    BUNDLED_WORLD_SETS,
    WorldFileError,
    concatenate_world_sets,
    load_world_set,
    save_world_set,
)

DATA = Path(generator.__file__).parent / "data"


def _same_world(a, b):
    np.testing.assert_array_equal(a.grid, b.grid)
    np.testing.assert_array_equal(a.cspace, b.cspace)
    np.testing.assert_array_equal(a.path_cells, b.path_cells)
    np.testing.assert_array_equal(a.cylinders_xy, b.cylinders_xy)
    np.testing.assert_array_equal(a.metrics, b.metrics)
    assert a.optimal_time == b.optimal_time


def test_shipped_tuning_set_is_what_the_documented_command_generates():
    args = build_parser().parse_args(shlex.split(generator.TUNING_COMMAND)[1:])
    assert Path(args.out).name == BUNDLED_WORLD_SETS["tuning"]
    assert (args.fill, args.smoothing) == (
        generator.TUNING_FILL_PERCENTS,
        generator.TUNING_SMOOTHING_PASSES,
    )
    assert generator.TUNING_COMMAND in (DATA / "README.md").read_text()
    shipped = load_world_set("tuning")
    settings = len(args.fill) * len(args.smoothing)
    assert len(shipped) == args.n * settings == 96
    # World i of a block does not depend on n, so the first of each block suffices (all 96
    # take 9 s, mostly fill 0.30 with 2 passes, where few draws are connected).
    again = generator.generate_world_grid(1, args.fill, args.smoothing, args.seed)
    for block in range(settings):
        _same_world(again[block], shipped[args.n * block])


def test_one_setting_gives_exactly_the_single_fill_worlds(tmp_path):
    grid = generator.generate_world_grid(3, [0.2], [3], seed=11)
    single = generator.generate_world_set(3, 0.2, 3, seed=11)
    for key, value in single.arrays().items():
        np.testing.assert_array_equal(grid.arrays()[key], value, err_msg=key)
    out = tmp_path / "w.npz"
    argv = ["worlds", "generate", "--n", "3", "--fill", "0.2", "--smoothing", "3"]
    assert main([*argv, "--seed", "11", "--out", str(out)]) == 0
    for key, value in single.arrays().items():
        np.testing.assert_array_equal(load_world_set(out).arrays()[key], value, err_msg=key)


def test_grid_blocks_are_fill_major_with_one_seed_stream_each():
    grid = generator.generate_world_grid(1, [0.15, 0.3], [2, 4], seed=5)
    settings = [(0.15, 2), (0.15, 4), (0.3, 2), (0.3, 4)]
    assert len(grid) == 4
    for k, (fill, passes) in enumerate(settings):
        seed = 5 if k == 0 else (5, k)
        _same_world(grid[k], generator.generate_world_set(1, fill, passes, seed)[0])
    assert len({grid[k].grid.tobytes() for k in range(4)}) == 4


def test_concatenation_keeps_every_world_and_refuses_another_task(tmp_path):
    a = generator.generate_world_set(2, 0.2, 3, seed=1)
    b = generator.generate_world_set(3, 0.25, 2, seed=2)
    both = concatenate_world_sets([a, b], source="a+b")
    assert len(both) == 5 and both.paths.shape[1] == max(a.paths.shape[1], b.paths.shape[1])
    for i, world in enumerate([*a, *b]):
        _same_world(both[i], world)
    save_world_set(tmp_path / "ab.npz", both)
    assert len(load_world_set(tmp_path / "ab.npz")) == 5
    arrays = b.arrays() | {"goal": np.array([0.0, 20.0])}
    other_task = type(b)(**arrays, source="moved goal")
    with pytest.raises(WorldFileError, match="moved goal: key 'goal' differs"):
        concatenate_world_sets([a, other_task], source="x")


def test_bundled_sets_load_by_name():
    assert len(load_world_set("barn")) == len(load_world_set(None)) == 300
    tuning = load_world_set("tuning")
    assert tuning.source.endswith("tuning_worlds.npz")
    np.testing.assert_array_equal(tuning.start, load_world_set("barn").start)


def test_a_file_that_is_not_an_npz_gets_our_message(tmp_path, capsys):
    text = tmp_path / "worlds.csv"
    text.write_text("x,y\n1,2\n")
    single = tmp_path / "grid.npy"
    np.save(single, np.zeros((30, 30)))
    pickled = tmp_path / "worlds.pkl"
    pickled.write_bytes(pickle.dumps({"grids": np.zeros((1, 30, 30))}))
    for path, what in ((text, "not an .npz archive"), (single, "a single .npy array")):
        with pytest.raises(WorldFileError, match=f"{path.name}: {what}; expected an .npz world"):
            load_world_set(path)
    with pytest.raises(WorldFileError) as error:
        load_world_set(pickled)
    assert "expected an .npz world set" in str(error.value)
    assert "pickle" not in str(error.value)
    assert main(["worlds", "show", "--index", "0", "--worlds", str(pickled)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pickle" not in err and str(pickled) in err
