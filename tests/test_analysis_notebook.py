"""analysis/barn_results.ipynb end to end, and the table/figure code it imports."""

import json
import math
from pathlib import Path

import nbformat
import numpy as np
import pytest
from nbclient import NotebookClient

from lflh_drake import reporting as barn_tables
from lflh_drake.evaluation import ResultsWriter
from lflh_drake.io import atomic_write_json

ANALYSIS = Path(__file__).resolve().parents[1] / "analysis"


def _write_results(path, worlds, trials, success_rate, mean_time, seed, time_limit=50.0):
    """Synthetic results of a planner: per-world times around ``mean_time``."""
    rng = np.random.default_rng(seed)
    with ResultsWriter(path) as writer:
        for world in worlds:
            for trial in range(trials):
                success = bool(rng.random() < success_rate)
                time_s = float(mean_time * (1.0 + world / 100) * rng.uniform(0.8, 1.2))
                writer.append(
                    {
                        "world": world,
                        "trial": trial,
                        "success": success,
                        "collision": not success,
                        "timeout": False,
                        "time_s": time_s if success else 1.0,
                        "score": 0.5 * 5.0 / max(time_s, 10.0) if success else 0.0,
                        "error": "",
                    }
                )
    atomic_write_json(Path(path).parent / "settings.json", {"time_limit": time_limit})
    return path


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    root = tmp_path_factory.mktemp("results")
    worlds = list(range(0, 300, 30))
    specs = []
    for label, rate, mean, seed in (
        ("DWA 2.0", 0.9, 20.0, 1),
        ("LfH 0.4", 0.2, 14.0, 2),  # fails most runs: infinity in Table I
        ("LfLH 2.0", 1.0, 8.0, 3),
        ("LfLH 1.0", 1.0, 10.0, 4),
    ):
        folder = root / label.replace(" ", "-")
        folder.mkdir()
        _write_results(folder / "results.csv", worlds, 3, rate, mean, seed)
        specs.append({"label": label, "path": str(folder / "results.csv")})
    # One errored run: a failure with score 0 in every table.
    with ResultsWriter(root / "DWA-2.0" / "results.csv") as writer:
        writer.append({"world": 299, "trial": 0, "error": "RuntimeError: boom"})
    return specs


def test_table_one_layout_and_infinity(results):
    sets = barn_tables.load_result_sets(results)
    table = barn_tables.table_one(sets)
    assert list(table) == ["DWA", "LfH", "LfLH"]
    assert list(table["LfLH"]) == ["2.0", "1.0"]
    assert table["LfH"]["0.4"].is_infinite
    assert not table["LfLH"]["2.0"].is_infinite
    text = barn_tables.table_markdown(sets, "time")
    lines = text.splitlines()
    assert lines[0].split("|")[1:5] == [" method ", " 0.4 ", " 1.0 ", " 2.0 "]
    lfh = next(line for line in lines if line.startswith("| LfH |"))
    assert "∞" in lfh
    assert "±" in next(line for line in lines if line.startswith("| LfLH |"))
    assert len(sets[0].rows) == 31  # the errored run counts
    errored = next(row for row in sets[0].rows if row["error"])
    assert errored["world"] == 299
    assert sets[0].summary["errors"] == 1 and sets[0].summary["worlds"] == 11


def test_world_order_follows_the_reference():
    def rows(times):
        return [
            {"world": w, "trial": 0, "success": not math.isnan(t), "time_s": t, "error": ""}
            for w, t in times.items()
        ]

    reference = barn_tables.ResultSet(
        "DWA 2.0", "DWA", "2.0", Path("."), rows({0: 30.0, 1: 10.0, 2: math.nan, 3: 20.0})
    )
    other = barn_tables.ResultSet("LfLH 2.0", "LfLH", "2.0", Path("."), rows({5: 1.0}))
    assert barn_tables.world_order(reference, [other]) == [1, 3, 0, 2, 5]
    slope, intercept = barn_tables.trend_line(np.array([0.0, 1.0, 2.0]), np.array([1.0, 3.0, 5.0]))
    assert (slope, intercept) == pytest.approx((2.0, 1.0))


def test_notebook_runs_end_to_end(results, tmp_path, monkeypatch):
    out = tmp_path / "analysis"
    monkeypatch.setenv("LFLH_RESULTS", json.dumps(results))
    monkeypatch.setenv("LFLH_ANALYSIS_OUT", str(out))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    notebook = nbformat.read(ANALYSIS / "barn_results.ipynb", as_version=4)
    client = NotebookClient(
        notebook, timeout=120, kernel_name="python3", resources={"metadata": {"path": ANALYSIS}}
    )
    client.execute()
    png = out / "barn_per_world_times.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    tables = (out / "barn_tables.md").read_text()
    assert "Table I" in tables and "∞" in tables and "BARN score" in tables
    outputs = json.dumps([cell.get("outputs", []) for cell in notebook.cells])
    assert "∞" in outputs or "\\u221e" in outputs
