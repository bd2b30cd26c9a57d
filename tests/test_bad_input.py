"""Bad input of every kind, generated: command-line arguments and damaged run folders.
Each case exits 2 with one line naming the argument or the file — never a traceback —
and a finished run is never changed (checksums)."""

import json
import shutil
import tempfile
from pathlib import Path

import pytest
from conftest import checksums
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from rampbench.cli import app
from rampbench.config import EnvSettings
from rampbench.runs import complete_run

FUZZ = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
runner = CliRunner()


def _one_clean_line(result) -> None:
    assert result.exit_code == 2, (result.exit_code, result.output)
    assert "Traceback" not in result.output
    text = result.output.strip()
    assert len(text.splitlines()) == 1, text  # one line, never a usage box
    assert text.lower().startswith("error:"), text


def _invalid(valid: set[str]):
    return st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12).filter(
        lambda s: s not in valid and not s.startswith("-")
    )


@FUZZ
@given(
    option=st.sampled_from(["--method", "--scenario", "--density", "--sensing", "--variant"]),
    value=_invalid(
        {
            "random",
            "rule-based",
            "cut-in",
            "cut-out",
            "low",
            "medium",
            "high",
            "kalman",
            "raw",
            "onboard",
            "",
            "per-hrl",
            "robust-hrl",
            "d3qn-ddpg",
            "hids-drl",
        }
    ),  # fmt: skip
)
def test_evaluate_rejects_unknown_names(option, value):
    args = {"--method": "random", "--scenario": "cut-in"}
    args[option] = value
    flat = [x for pair in args.items() for x in pair]
    _one_clean_line(runner.invoke(app, ["evaluate", *flat, "--episodes", "1"]))


@FUZZ
@given(
    command=st.sampled_from(["evaluate", "train", "render"]),
    option=st.sampled_from(["--episodes", "--seed", "--decisions", "--every"]),
    value=st.one_of(
        st.integers(max_value=0),
        st.text(max_size=6).filter(
            lambda s: not s.strip().lstrip("-").isdigit() and not s.startswith("-")
        ),
    ),
)
def test_numbers_out_of_range_or_not_numbers(command, option, value, tmp_path):
    base = {
        "evaluate": ["--method", "random", "--scenario", "cut-in"],
        "train": ["--method", "per-hrl", "--scenario", "cut-in", "--profile", "smoke",
                  "--out", str(tmp_path / "runs")],
        "render": ["--method", "random", "--scenario", "cut-in",
                   "--out", str(tmp_path / "a.gif")],
    }[command]  # fmt: skip
    if command == "evaluate" and option in ("--decisions", "--every"):
        option = "--episodes"
    if command == "train" and option != "--episodes":
        option = "--episodes"
    if command == "render" and option == "--episodes":
        option = "--every"
    if option == "--seed" and isinstance(value, int) and value == 0:
        value = -1  # seed 0 is a valid seed; every other generated value is not
    _one_clean_line(runner.invoke(app, [command, *base, option, str(value)]))


@pytest.fixture(scope="module")
def runs(finished, tmp_path_factory):
    """The shared finished PER-HRL run and a Robust-HRL one (whose policy is foreign)."""
    other = tmp_path_factory.mktemp("runs") / "cut-in" / "robust-hrl" / "seed1"
    complete_run("robust-hrl", EnvSettings(scenario="cut-in"), other, eval_episodes=1, seed=1,
                 episodes=1, method_config={"learning_starts": 16, "batch_size": 8})  # fmt: skip
    return finished, other


DAMAGE = ("truncate", "garbage", "non-utf8", "empty", "delete")


def _damage(path, how: str, cut: float) -> None:
    data = path.read_bytes()
    if how == "truncate":
        path.write_bytes(data[: max(1, int(len(data) * cut))])
    elif how == "garbage":
        path.write_bytes(b"\x00\x01not what it should be\x02" * 3)
    elif how == "non-utf8":
        path.write_bytes(b"\xff\xfe\xfa" + data[:20])
    elif how == "empty":
        path.write_bytes(b"")
    else:
        path.unlink()


@FUZZ
@given(
    name=st.sampled_from(["config.json", "policy.pt", "eval_summary.json", "selection.json"]),
    how=st.sampled_from(DAMAGE),
    cut=st.floats(0.05, 0.95),
)
def test_damaged_run_folders_fail_cleanly_and_change_nothing(runs, name, how, cut, tmp_path):
    source, _ = runs
    run = tmp_path / "cut-in" / "per-hrl" / f"damaged-{name}-{how}"
    if run.exists():
        shutil.rmtree(run)
    shutil.copytree(source, run)
    _damage(run / name, how, cut)
    before = checksums(run)
    out = Path(tempfile.mkdtemp(dir=tmp_path)) / "out"  # examples share tmp_path
    result = runner.invoke(app, ["evaluate", "--run", str(run), "--episodes", "1",
                                 "--out", str(out)])  # fmt: skip
    assert checksums(run) == before
    if name in ("eval_summary.json", "selection.json"):
        # neither is read to re-evaluate a run elsewhere: the evaluation goes on
        assert result.exit_code == 0, result.output
        assert (out / "eval_summary.json").exists()
        return
    _one_clean_line(result)
    assert name in result.output, result.output  # the message names the damaged file


@FUZZ
@given(
    key=st.sampled_from(["seed", "method", "method_config", "env_settings", "variant"]),
    value=st.one_of(
        st.text(max_size=5),
        st.integers(),
        st.lists(st.integers(), max_size=2),
        st.none(),
        st.floats(allow_nan=True),
    ),
)
def test_config_values_of_the_wrong_type(runs, key, value, tmp_path):
    source, _ = runs
    run = tmp_path / "cut-in" / "per-hrl" / "typed"
    if run.exists():
        shutil.rmtree(run)
    shutil.copytree(source, run)
    config = json.loads((run / "config.json").read_text())
    if type(value) is type(config[key]) and value == config[key]:
        return  # not wrong
    config[key] = value
    (run / "config.json").write_text(json.dumps(config))
    before = checksums(run)
    result = runner.invoke(app, ["evaluate", "--run", str(run), "--episodes", "1",
                                 "--out", str(tmp_path / "o")])  # fmt: skip
    assert checksums(run) == before
    if key == "seed" and type(value) is int and value >= 0:  # another seed: a valid run
        assert result.exit_code == 0, result.output
        shutil.rmtree(tmp_path / "o")
        return
    _one_clean_line(result)  # anything else is refused, never silently used


def test_another_methods_policy_and_unknown_config_keys(runs, tmp_path):
    source, other = runs
    swapped = tmp_path / "cut-in" / "per-hrl" / "swapped"
    shutil.copytree(source, swapped)
    shutil.copy(other / "policy.pt", swapped / "policy.pt")
    result = runner.invoke(app, ["evaluate", "--run", str(swapped), "--episodes", "1",
                                 "--out", str(tmp_path / "o1")])  # fmt: skip
    _one_clean_line(result)
    assert "policy.pt" in result.output
    odd = tmp_path / "cut-in" / "per-hrl" / "odd"
    shutil.copytree(source, odd)
    config = json.loads((odd / "config.json").read_text())
    config["env_settings"]["colour"] = "blue"
    (odd / "config.json").write_text(json.dumps(config))
    result = runner.invoke(app, ["evaluate", "--run", str(odd), "--episodes", "1",
                                 "--out", str(tmp_path / "o2")])  # fmt: skip
    _one_clean_line(result)
    assert "colour" in result.output
