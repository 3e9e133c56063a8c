"""Config files as hostile input: alias bombs, FIFOs and devices, huge files, huge values, and
range errors that name the file like type errors do."""

from __future__ import annotations

import os
import threading
import time

import pytest

from cobl.cli import main
from cobl.config import MAX_CONFIG_BYTES, MAX_YAML_NODES, TrainRunConfig, load_config, save_config
from cobl.errors import ConfigError, quoted


def _bomb(levels: int, width: int = 9) -> str:
    """``train.steps`` holding ``levels`` anchored lists, each ``width`` aliases of the one
    before: ``width ** levels`` values once expanded, in a few hundred bytes."""
    names = "abcdefghijklmnop"[:levels]
    rows = ["&a [" + ",".join(["x"] * width) + "]"]
    rows += [f"&{name} [" + ",".join([f"*{before}"] * width) + "]" for before, name in zip(names, names[1:])]
    return "train:\n  steps:\n" + "".join(f"    - {row}\n" for row in rows)


@pytest.mark.parametrize("levels, size", [(9, 349), (11, 425)])  # 9**9 = 387 million values; 9**11 = 31 billion
def test_yaml_alias_bombs_are_refused_at_once(tmp_path, capsys, levels, size):
    path = tmp_path / "bomb.yaml"
    path.write_text(_bomb(levels))
    assert path.stat().st_size == size  # bytes
    t0 = time.perf_counter()
    with pytest.raises(ConfigError) as error:
        load_config(path)
    assert time.perf_counter() - t0 < 2.0
    assert str(error.value) == f"{path}: too many YAML aliases (the document expands to more than {MAX_YAML_NODES} values)"
    code = main(["train", "--config", str(path), "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err == f"cobl: error: {error.value}\n"


def test_a_recursive_alias_is_refused(tmp_path):
    path = tmp_path / "loop.yaml"
    path.write_text("train:\n  betas: &b [0.9, *b]\n")
    with pytest.raises(ConfigError, match="too many YAML aliases"):
        load_config(path)


def test_aliases_within_the_limit_still_work_and_big_values_are_quoted_short(tmp_path):
    path = tmp_path / "ok.yaml"
    path.write_text("train: {betas: &b [0.9, 0.99]}\n")
    assert load_config(path).train.betas == (0.9, 0.99)
    path.write_text(_bomb(4, 9))  # 9**4 = 6561 values: parsed, then a short type error
    with pytest.raises(ConfigError) as error:
        load_config(path)
    message = str(error.value)
    assert message.startswith(f"{path}: TrainRunConfig.train.steps: expected int, got [[") and len(message) < len(str(path)) + 140


def test_quoted_bounds_any_value():
    nested = ["x"] * 9
    for _ in range(30):
        nested = [nested] * 9  # 9**31 values: repr() would never finish
    assert len(quoted(nested)) <= 80
    assert quoted("y" * 10**6).startswith("'yyy") and len(quoted("y" * 10**6)) <= 80
    assert quoted(10**5000) == "<int>"  # beyond str()'s digit limit
    assert quoted(-0.001) == "-0.001" and quoted("32") == "'32'"


@pytest.mark.parametrize("kind", ["fifo", "device", "folder"])
def test_config_that_is_not_a_regular_file_is_refused_without_blocking(tmp_path, capsys, kind):
    if kind == "fifo":
        path = tmp_path / "c.yaml"
        os.mkfifo(path)
        expected = "not a regular file (a FIFO)"
    elif kind == "device":
        path, expected = "/dev/zero", "not a regular file (a character device)"
    else:
        path, expected = tmp_path, "not a regular file (a folder)"
    result = {}
    worker = threading.Thread(target=lambda: result.setdefault("code", main(
        ["train", "--config", str(path), "--out", str(tmp_path / "out"), "--no-progress"])), daemon=True)
    worker.start()
    worker.join(timeout=30)
    assert not worker.is_alive(), "cobl train blocked on the config file"
    assert result["code"] == 2
    assert capsys.readouterr().err == f"cobl: error: {path}: {expected}\n"


def test_config_larger_than_the_cap_is_refused(tmp_path):
    path = tmp_path / "big.yaml"
    path.write_text("# " + "x" * MAX_CONFIG_BYTES + "\n")
    with pytest.raises(ConfigError, match=rf"^{path}: larger than 1048576 bytes$"):
        load_config(path)
    path.write_text("# " + "x" * 1000 + "\ntrain: {steps: 7}\n")  # comments below the cap are fine
    assert load_config(path).train.steps == 7


@pytest.mark.parametrize("text", ["[" * 100_000, "a: " + "[" * 100_000])
@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_deeply_nested_config_is_one_error(tmp_path, text, suffix):
    path = tmp_path / f"deep{suffix}"
    path.write_text(text)
    with pytest.raises(ConfigError, match=rf"^{path}: not a valid config file"):
        load_config(path)


@pytest.mark.parametrize("text, fragment", [
    ("train: {lr: -0.001}\n", "train.lr: must be a finite number > 0, got -0.001"),
    ("train: {steps: 0}\n", "train.steps: must be >= 1, got 0"),
    ("train: {precision: fp8}\n", "train.precision: must be 'fp32' or 'bf16' or 'fp16', got 'fp8'"),
    ("data: {horizon: 15}\nmodel: {channel_mults: [1, 2]}\n",
     r"data.horizon: must be a positive multiple of 2 \(model.channel_mults has 2 levels\), got 15"),
    ("data: {source: " + "z" * 5000 + "}\n", "data.source: must be 'eth_ucy' or 'synthetic', got 'zzz"),
    ("model: {base_channels: '32'}\n", "TrainRunConfig.model.base_channels: expected int, got '32'"),
])
def test_range_and_type_errors_both_name_the_file(tmp_path, capsys, text, fragment):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=rf"^{path}: {fragment}") as error:
        load_config(path)
    assert len(str(error.value)) < len(str(path)) + 200  # the 5000-character value is quoted short
    code = main(["train", "--config", str(path), "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err == f"cobl: error: {error.value}\n"


def test_saved_configs_load_back(tmp_path):
    for suffix in (".yaml", ".json"):
        save_config(TrainRunConfig(), tmp_path / f"c{suffix}")
        assert load_config(tmp_path / f"c{suffix}") == TrainRunConfig()
