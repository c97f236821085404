"""Model cards: written by the training commands, read for every shipped model, shipped."""

import csv
import hashlib
import json
import shlex
import shutil
from dataclasses import asdict

import numpy as np
import pytest
import torch

from lflh_drake.cli import main
from lflh_drake.datasets import load_plans, save_plans
from lflh_drake.diagrams.hallucination_synthesis import synthesize_training_set
from lflh_drake.diagrams.open_space_collection import CollectionSettings, run_collection
from lflh_drake.hallucination.training import TrainingConfig, load_hallucinator
from lflh_drake.models import (
    MODELS_DIR_ENV,
    model_provenance,
    resolve_model,
    shipped_models,
)
from lflh_drake.models.cards import (
    CARD_KEYS,
    CARD_SCHEMA,
    LEGACY_CARD_KEYS,
    LEGACY_CARDS,
    ModelCardError,
    card_command,
    git_state,
    invocation_command,
    read_model_card,
)
from lflh_drake.planner.depth_planner import is_depth_planner_file, load_depth_planner
from lflh_drake.planner.model import load_planner
from lflh_drake.planner.training import PlannerTrainingConfig, train_planner
from lflh_drake.synthesis import SynthesisConfig


def _load_any_planner(path):
    """The quadrotor's depth planner or the Jackal's LiDAR planner, by the file's format."""
    return load_depth_planner(path) if is_depth_planner_file(path) else load_planner(path)


LOADERS = {"planner": _load_any_planner, "hallucinator": load_hallucinator}


def _sha256(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _rows(path):
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """plans.npz -> (CLI) hallucinator -> training set, all tiny."""
    root = tmp_path_factory.mktemp("chain")
    plans = root / "plans.npz"
    save_plans(plans, run_collection(CollectionSettings(max_speed=1.0, minutes=0.3, seed=3)))
    argv = ["hallucinate", "train", "--plans", str(plans), "--out", str(root / "halluc")]
    argv += ["--epochs", "1", "--batch-size", "16", "--max-plans", "24", "--no-plot", "--quiet"]
    assert main(argv) == 0
    hallucinator = root / "halluc" / "hallucinator.pt"
    synthesize_training_set(
        plans, hallucinator, root / "synth", SynthesisConfig(sets_per_plan=2), workers=1
    )
    return {"root": root, "plans": plans, "argv": argv, "hallucinator": hallucinator}


@pytest.fixture()
def shipped_here(monkeypatch):
    monkeypatch.delenv(MODELS_DIR_ENV, raising=False)


# --------------------------------------------------------------------------- shipped models


@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_every_shipped_model_loads_and_its_card_names_a_command(kind, shipped_here):
    names = shipped_models(kind)
    assert "jackal-2.0" in names
    for name in names:
        weights = resolve_model(name, kind)
        LOADERS[kind](weights)
        card = model_provenance(name, kind)
        assert card_command(card).startswith("lflh ")
        if "schema" in card:  # written by a training command: it describes these weights
            assert card["kind"] == kind and card["name"] == name
            assert card["weights"]["sha256"] == _sha256(weights)
        else:
            assert (kind, name) in LEGACY_CARDS, f"{kind}-{name}: hand-typed and not listed"


def test_jackal_2_1_differs_from_jackal_2_0_only_by_its_action_lead(shipped_here):
    # The README's recipe: jackal-2.0's hallucinator and synthesis, labels 0.2 s along
    # the plan instead of 0.1 s, plans collected on the kinematic plant with seed 0.
    old, new = (model_provenance(name, "planner") for name in ("jackal-2.0", "jackal-2.1"))
    old_set, new_set = old["upstream"]["training_set"], new["upstream"]["training_set"]
    assert (old_set["action_index"], new_set["action_index"]) == (5, 10)
    shipped_hallucinator = _sha256(resolve_model("jackal-2.0", "hallucinator"))
    assert new_set["hallucinator_sha256"] == shipped_hallucinator
    for key in sorted(set(old_set) - {"action_index", "hallucinator", "plans", "plans_sha256"}):
        assert new_set.get(key) == old_set[key], key
    assert new["settings"] == old["settings"]


def test_legacy_cards_are_exactly_the_listed_hand_typed_ones(shipped_here):
    # An entry whose model was re-shipped with a real card must leave the list.
    for kind, name in LEGACY_CARDS:
        card = model_provenance(name, kind)
        assert "schema" not in card, f"{kind}-{name} has a schema card: drop it from LEGACY_CARDS"
        assert all(card[key] for key in LEGACY_CARD_KEYS)


# --------------------------------------------------------------------------- written cards


def test_hallucinator_card_records_command_hashes_settings_and_losses(trained):
    folder = trained["root"] / "halluc"
    card = read_model_card(folder / "hallucinator.json")
    assert card["schema"] == CARD_SCHEMA and set(card) == set(CARD_KEYS)
    assert card["kind"] == "hallucinator" and card["name"] == "hallucinator"
    assert card["command"] == shlex.join(["lflh", *trained["argv"]])
    assert card["data"]["plans"]["sha256"] == _sha256(trained["plans"])
    assert card["weights"] == {
        "file": "hallucinator.pt",
        "sha256": _sha256(folder / "hallucinator.pt"),
    }
    expected = TrainingConfig(epochs=1, batch_size=16, max_plans=24)
    assert card["settings"]["training"] == json.loads(json.dumps(asdict(expected)))
    assert card["upstream"]["plans"] == load_plans(trained["plans"]).settings
    log = _rows(folder / "log.csv")
    for split in ("train", "held_out"):
        rows = [row for row in log if row["split"] == split]
        for end, row in (("first", rows[0]), ("last", rows[-1])):
            recorded = card["loss_curve"][split][end]
            assert recorded["loss"] == float(row["loss"])
            assert recorded["reconstruction"] == float(row["reconstruction"])
    assert card["epochs"] == card["loss_curve"]["epochs"] == 1
    assert card["wall_time_s"] == card["sessions"][0]["wall_time_s"] > 0.0
    assert card["versions"]["numpy"] == np.__version__
    assert card["versions"]["torch"] == torch.__version__
    git = card["git"]
    assert git is None or (len(git["commit"]) == 40 and isinstance(git["dirty"], bool))


def test_planner_card_records_the_training_set_and_the_hallucinator_card(trained, tmp_path):
    data = trained["root"] / "synth"
    tmp_path = tmp_path / "a" / "new" / "folder"  # made by the training, as --out says
    out = train_planner(
        data, tmp_path / "p.pt", PlannerTrainingConfig(epochs=2), progress=False, command="lflh x"
    )
    card = read_model_card(tmp_path / "p.json")
    assert card["command"] == "lflh x" and card["name"] == "p" and card["kind"] == "planner"
    assert card["data"]["training_set"]["sha256"] == _sha256(data / "training_set.npz")
    assert card["weights"]["sha256"] == _sha256(out)
    assert card["settings"]["training"] == json.loads(json.dumps(asdict(PlannerTrainingConfig(2))))
    with np.load(data / "training_set.npz") as archive:
        synthesis = json.loads(str(archive["settings"]))
    assert card["upstream"]["training_set"] == synthesis
    hallucinator_card = read_model_card(trained["hallucinator"].with_suffix(".json"))
    upstream = card["upstream"]["hallucinator"]
    assert upstream["command"] == hallucinator_card["command"]
    assert upstream["weights_sha256"] == _sha256(trained["hallucinator"]) and upstream["matches"]
    log = _rows(tmp_path / "p.csv")
    assert len(log) == card["epochs"] == 2
    assert card["loss_curve"]["held_out"]["first"]["loss"] == float(log[0]["held_out_loss"])
    assert card["loss_curve"]["held_out"]["last"]["loss"] == float(log[-1]["held_out_loss"])
    assert card["loss_curve"]["train"]["last"]["loss"] == float(log[-1]["train_loss"])


def test_a_resumed_training_adds_its_session_to_the_card(trained, tmp_path):
    data, out = trained["root"] / "synth", tmp_path / "p.pt"
    train_planner(data, out, PlannerTrainingConfig(epochs=1), progress=False, command="lflh a")
    first = read_model_card(tmp_path / "p.json")
    train_planner(
        data, out, PlannerTrainingConfig(epochs=3), resume=True, progress=False, command="lflh b"
    )
    card = read_model_card(tmp_path / "p.json")
    assert [(s["command"], s["epochs"]) for s in card["sessions"]] == [
        ("lflh a", [0, 1]),
        ("lflh b", [1, 3]),
    ]
    assert card["command"] == "lflh b" and card["epochs"] == 3
    assert card["wall_time_s"] == pytest.approx(sum(s["wall_time_s"] for s in card["sessions"]))
    assert card["weights"]["sha256"] == _sha256(out) != first["weights"]["sha256"]
    log = _rows(tmp_path / "p.csv")
    assert len(log) == 3
    assert card["loss_curve"]["held_out"]["first"] == first["loss_curve"]["held_out"]["first"]
    assert card["loss_curve"]["held_out"]["last"]["loss"] == float(log[-1]["held_out_loss"])


# --------------------------------------------------------------------------- shipping


def test_ship_round_trip_into_a_temporary_models_folder(trained, tmp_path, monkeypatch, capsys):
    models = tmp_path / "models"
    monkeypatch.setenv(MODELS_DIR_ENV, str(models))
    planner = train_planner(
        trained["root"] / "synth",
        tmp_path / "p.pt",
        PlannerTrainingConfig(epochs=1),
        progress=False,
    )
    ship = ["models", "ship", "--kind", "planner", "--from", str(planner), "--name", "test-1"]
    assert main(ship) == 0
    shipped = models / "planner-test-1.pt"
    assert shipped.read_bytes() == planner.read_bytes()
    card = read_model_card(models / "planner-test-1.json")
    original = read_model_card(tmp_path / "p.json")
    assert card["name"] == "test-1" and card["shipped_from"] == str(planner)
    assert card["weights"] == {"file": shipped.name, "sha256": original["weights"]["sha256"]}
    assert card["command"] == original["command"] and card["data"] == original["data"]
    assert resolve_model("test-1", "planner") == shipped and shipped_models("planner") == ["test-1"]
    load_planner(shipped)
    assert model_provenance("test-1", "planner") == card
    folder = ["--kind", "hallucinator", "--from", str(trained["hallucinator"].parent)]
    assert main(["models", "ship", *folder, "--name", "h-1"]) == 0
    assert load_hallucinator(resolve_model("h-1", "hallucinator")).encoder is not None
    capsys.readouterr()
    assert main(["models", "list"]) == 0
    listing = capsys.readouterr().out
    assert "planner-test-1" in listing and original["command"] in listing
    assert "hallucinator-h-1" in listing and shlex.join(["lflh", *trained["argv"]]) in listing

    assert main(ship) == 2  # shipped already
    assert "--replace" in capsys.readouterr().err
    assert main([*ship, "--replace"]) == 0
    wrong_kind = ["models", "ship", "--kind", "hallucinator", "--from", str(planner)]
    assert main([*wrong_kind, "--name", "x"]) == 2
    assert "not an lflh hallucinator" in capsys.readouterr().err
    shutil.copy(planner, tmp_path / "q.pt")
    shutil.copy(tmp_path / "p.json", tmp_path / "q.json")
    torch.save(torch.load(tmp_path / "q.pt", weights_only=False) | {"x": 1}, tmp_path / "q.pt")
    tampered = ["models", "ship", "--kind", "planner", "--from", str(tmp_path / "q.pt")]
    assert main([*tampered, "--name", "q"]) == 2
    assert "SHA-256 differs" in capsys.readouterr().err
    assert not (models / "planner-q.pt").exists()


def test_a_hand_typed_card_cannot_be_shipped(tmp_path, monkeypatch, capsys, shipped_here):
    for suffix in (".pt", ".json"):
        shutil.copy(
            resolve_model("jackal-1.0", "planner").with_suffix(suffix), tmp_path / f"l{suffix}"
        )
    monkeypatch.setenv(MODELS_DIR_ENV, str(tmp_path / "models"))
    argv = ["models", "ship", "--kind", "planner", "--from", str(tmp_path / "l.pt")]
    assert main([*argv, "--name", "legacy"]) == 2
    assert "hand-typed" in capsys.readouterr().err


# --------------------------------------------------------------------------- pieces


def test_git_state_is_null_without_git_or_outside_a_checkout(tmp_path, monkeypatch):
    (tmp_path / "__init__.py").write_text("")
    assert git_state(tmp_path) is None  # not a repository
    monkeypatch.setenv("PATH", str(tmp_path))  # no git executable at all
    assert git_state() is None


def test_invocation_command_is_the_lflh_command_line(monkeypatch):
    monkeypatch.setattr("sys.argv", ["/venv/bin/lflh", "planner", "train", "--out", "a b.pt"])
    assert invocation_command() == "lflh planner train --out 'a b.pt'"
    monkeypatch.setattr("sys.argv", ["bench.py", "--x"])
    assert invocation_command() == "python bench.py --x"


def test_bad_cards_name_the_file_and_the_key(tmp_path):
    path = tmp_path / "m.json"
    with pytest.raises(ModelCardError, match="no model card"):
        read_model_card(path)
    path.write_text("{not json")
    with pytest.raises(ModelCardError, match="m.json: not a JSON model card"):
        read_model_card(path)
    path.write_text(json.dumps({"schema": CARD_SCHEMA, "name": "m"}))
    with pytest.raises(ModelCardError, match=r"m.json: missing key\(s\) \['kind'"):
        read_model_card(path)
    path.write_text(json.dumps({"name": "m", "kind": "planner"}))
    with pytest.raises(ModelCardError, match="legacy model card misses"):
        read_model_card(path)
