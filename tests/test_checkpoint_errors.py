"""Damaged checkpoints and config files fail as one CoblError line naming the file and field."""

import dataclasses
import json
import shutil
from pathlib import Path

import pytest

from cobl.cli import main
from cobl.config import TrainRunConfig, load_config, save_config
from cobl.diffusion.checkpoint import CheckpointError, load_checkpoint, read_meta, read_run
from cobl.diffusion.train import train
from cobl.errors import ConfigError
from test_training import TINY

SHIPPED = Path(__file__).resolve().parents[1] / "src" / "cobl" / "checkpoints"
TWO_STEPS = dataclasses.replace(TINY, train=dataclasses.replace(TINY.train, steps=2, checkpoint_every=2, val_every=2))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("run") / "run"
    train(TWO_STEPS, folder, progress=False)
    return folder


@pytest.fixture
def plain(run, tmp_path):
    """A checkpoint folder with the public two files only, like the shipped ones."""
    folder = tmp_path / "plain"
    folder.mkdir()
    for name in ("checkpoint.json", "weights.safetensors"):
        shutil.copy(run / name, folder)
    return folder


def _edit_meta(folder, edit):
    meta = json.loads((folder / "checkpoint.json").read_text())
    edit(meta)
    (folder / "checkpoint.json").write_text(json.dumps(meta))


def _set(section, key, value):
    return lambda meta: meta["config"][section].__setitem__(key, value)


WEIGHTS_DAMAGE = {
    "empty": lambda data: b"",
    "truncated": lambda data: data[: len(data) // 2],
    "header only": lambda data: data[:8],
    "garbage": lambda data: b"\x00garbage" * 100,
}


@pytest.mark.parametrize("damage", list(WEIGHTS_DAMAGE))
def test_damaged_weights_name_the_file(plain, damage):
    path = plain / "weights.safetensors"
    path.write_bytes(WEIGHTS_DAMAGE[damage](path.read_bytes()))
    with pytest.raises(CheckpointError, match=r"plain/weights.safetensors: not a readable safetensors file"):
        load_checkpoint(plain)


@pytest.mark.parametrize("text, fragment", [
    ("[1, 2]", "checkpoint.json: expected a JSON object, got a JSON list"),
    ('"text"', "checkpoint.json: expected a JSON object, got a JSON str"),
    ("", "checkpoint.json: not valid JSON: Expecting value: line 1 column 1"),
    ("garbage{", "checkpoint.json: not valid JSON"),
    (b"\xff\xfe\x00binary", "checkpoint.json: not valid JSON"),
    ('{"format": 2}', "checkpoint.json: unsupported checkpoint format 2"),
])
def test_unreadable_metadata_names_the_file(plain, text, fragment):
    path = plain / "checkpoint.json"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    for read in (read_meta, load_checkpoint):
        with pytest.raises(CheckpointError, match=r"plain/" + fragment):
            read(plain)


@pytest.mark.parametrize("edit, fragment", [
    (lambda meta: meta.__setitem__("step", "2"), "'step' must be a non-negative integer, got '2'"),
    (lambda meta: meta.pop("config"), "'config' must be a JSON object, got None"),
    (lambda meta: meta.__setitem__("losses", []), "'losses' must be a JSON object"),
    (_set("model", "base_channels", "32"), "invalid config: TrainRunConfig.model.base_channels: expected int, got '32'"),
    (_set("model", "base_channels", 8.0), "model.base_channels: expected int, got 8.0"),
    (_set("model", "base_channels", True), "model.base_channels: expected int, got True"),
    (_set("model", "channel_mults", [1, "2"]), r"model.channel_mults\[1\]: expected int, got '2'"),
    (_set("model", "channel_mults", 12), "model.channel_mults: expected a list of ints, got 12"),
    (_set("model", "kind", 3), "model.kind: expected str, got 3"),
    (_set("model", "state_condition", 1), "model.state_condition: expected bool, got 1"),
    (_set("diffusion", "v_start", "0.5"), "diffusion.v_start: expected float, got '0.5'"),
    (_set("train", "betas", [0.9]), r"train.betas: expected a list of 2 floats, got \[0.9\]"),
    (_set("data", "holdout", "students003.txt"), "data.holdout: expected a list of strs, got 'students003.txt'"),
    (_set("model", "extra", 1), r"TrainRunConfig.model: unknown keys \['extra'\]"),
    (_set("model", "groups", 3), "invalid config: model: cannot build the network"),
    (_set("model", "kind", "gan"), "invalid config: model.kind must be 'cobl' or 'diffuser', got 'gan'"),
])
def test_invalid_metadata_fields_are_named(plain, edit, fragment):
    _edit_meta(plain, edit)
    with pytest.raises(CheckpointError, match=fragment) as error:
        load_checkpoint(plain)
    assert "checkpoint.json" in str(error.value)


@pytest.mark.parametrize("field, value", [("base_channels", 16), ("channel_mults", [1, 2, 2]), ("kernel_size", 3),
                                          ("embed_dim", 8), ("goal_embedding", False)])
def test_weights_that_do_not_fit_the_config_give_one_line(plain, field, value):
    _edit_meta(plain, _set("model", field, value))
    with pytest.raises(CheckpointError, match=r"plain/weights.safetensors: weights do not match the model in .*checkpoint.json "
                                              r"\(check model.kind/base_channels/.*\): ") as error:
        load_checkpoint(plain)
    message = str(error.value)
    assert "\n" not in message and len(message) < 600
    assert "has shape" in message or "missing" in message or "unexpected" in message


def test_weights_and_metadata_from_different_saves_are_refused(plain):
    _edit_meta(plain, lambda meta: meta.__setitem__("step", 7))
    with pytest.raises(CheckpointError, match="weights.safetensors is from step 2 but .*checkpoint.json is from step 7"):
        load_checkpoint(plain)


def test_missing_files(plain, tmp_path):
    (plain / "weights.safetensors").unlink()
    with pytest.raises(CheckpointError, match="weights.safetensors not found"):
        load_checkpoint(plain)
    with pytest.raises(CheckpointError, match="no checkpoint at .*nowhere: checkpoint.json not found"):
        load_checkpoint(tmp_path / "nowhere")


@pytest.mark.parametrize("name", ["cobl", "cobl-1m", "cobl-minus", "diffuser"])
def test_shipped_checkpoints_still_load(name):
    if not (SHIPPED / name / "weights.safetensors").is_file():
        pytest.skip(f"{name} is not shipped")
    model, process, config, meta = load_checkpoint(SHIPPED / name)
    assert meta["step"] == config.train.steps and config.model.kind in ("cobl", "diffuser")
    assert not (SHIPPED / name / "run.json").exists()


def _damage_state(folder):
    state = next((folder / "steps").iterdir()) / "trainer_state.pt"
    state.write_bytes(state.read_bytes()[:100])


def _damage_step_json(folder):
    meta = next((folder / "steps").iterdir()) / "checkpoint.json"
    meta.write_text(meta.read_text().replace('"step": 2', '"step": 3'))


def _drop_state(folder):
    (next((folder / "steps").iterdir()) / "trainer_state.pt").unlink()


def _edit_record(edit):
    def damage(folder):
        record = json.loads((folder / "run.json").read_text())
        edit(record)
        (folder / "run.json").write_text(json.dumps(record))
    return damage


@pytest.mark.parametrize("damage, fragment", [
    (_damage_state, "trainer_state.pt: SHA-256 does not match .*run.json"),
    (_damage_step_json, "checkpoint.json: SHA-256 does not match .*run.json"),
    (_drop_state, "trainer_state.pt: not found, but .*run.json names it"),
    (lambda folder: (folder / "run.json").write_text("[]"), "run.json: expected a JSON object, got a JSON list"),
    (lambda folder: (folder / "run.json").write_text("{"), "run.json: not valid JSON"),
    (_edit_record(lambda record: record.__setitem__("folder", "../../etc")), "run.json: not a cobl run record"),
    (_edit_record(lambda record: record.pop("sha256")), "run.json: not a cobl run record"),
])
def test_damaged_runs_refuse_to_resume_or_load(run, tmp_path, capsys, damage, fragment):
    folder = tmp_path / "run"
    shutil.copytree(run, folder)
    damage(folder)
    with pytest.raises(CheckpointError, match=fragment):
        read_run(folder)
    config = tmp_path / "tiny.yaml"
    save_config(dataclasses.replace(TWO_STEPS, train=dataclasses.replace(TWO_STEPS.train, steps=4)), config)
    code = main(["train", "--config", str(config), "--out", str(folder), "--resume", "--no-progress"])
    _, err = capsys.readouterr()
    assert code == 2 and "Traceback" not in err and err.startswith("cobl: error: ") and err.count("\n") == 1
    assert "run.json" in err or "SHA-256" in err or "not found" in err


@pytest.mark.parametrize("text, fragment", [
    ("model: {base_channels: '32'}\n", "TrainRunConfig.model.base_channels: expected int, got '32'"),
    ("train: {lr: 2e-5}\n", r"train.lr: expected float, got '2e-5' \(YAML reads 2e-5 as text"),
    ("train: {steps: 1.5}\n", "train.steps: expected int, got 1.5"),
    ("train: {steps: true}\n", "train.steps: expected int, got True"),
    ("data: {rotate: 1}\n", "data.rotate: expected bool, got 1"),
    ("train: {betas: [0.9, 0.99, 0.999]}\n", "train.betas: expected a list of 2 floats"),
    ("model: [1, 2]\n", "TrainRunConfig.model: expected a mapping, got list"),
    ("- 1\n", "TrainRunConfig: expected a mapping, got list"),
    ("model: {base_channels: [\n", "not a valid config file"),
])
def test_config_files_are_type_checked(tmp_path, capsys, text, fragment):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=fragment) as error:
        load_config(path)
    assert str(error.value).startswith(str(path))
    code = main(["train", "--config", str(path), "--out", str(tmp_path / "out"), "--no-progress"])
    _, err = capsys.readouterr()
    assert code == 2 and "Traceback" not in err and fragment.split(":")[0].split(" ")[0].split("\\")[0] in err
    assert not (tmp_path / "out").exists()


def test_config_values_are_converted_where_safe(tmp_path):
    path = tmp_path / "ok.yaml"
    path.write_text("train: {lr: 1, betas: [0, 0.5]}\nmodel: {channel_mults: [1, 2]}\n")
    config = load_config(path)
    assert type(config.train.lr) is float and config.train.betas == (0.0, 0.5) and config.model.channel_mults == (1, 2)
    with pytest.raises(ConfigError, match="cannot read config .*missing.yaml"):
        load_config(tmp_path / "missing.yaml")
    assert load_config(path, TrainRunConfig) == config
