"""A run checked against a retraining of it, and a results root kept lean.

A run is a function of the code, its ``config.json`` and the seeds it was trained with:
training is deterministic, and a seed batch rounds floats as a batch
(``docs/scaling.md``, "Seed batches"), so the record names the batch
(``seed_batch``). :func:`verify_run` trains that batch again in a scratch folder, by the
path every run takes, and compares what the run recorded: every training row (wall
times aside), the validations, the selection and the selected weights' sha256. That
check is what lets a results root keep the weights of a few seeds only
(:func:`slim_root`): for the others the digest in ``selection.json`` stands for them;
rows are kept xz-compressed there (gzip before; both read).
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from rampbench.config import EnvSettings
from rampbench.evaluation import git_commit
from rampbench.files import compress_rows, file_sha256, read_csv_rows, same_cell, write_json
from rampbench.jobs import run_conditions

# checks that say what happened, not whether the run agrees with its retraining
NOTES = frozenset({"code", "kernels", "weights"})
# what depends on the machine and its load, not on the code and the configuration
WALL_TIMES = frozenset({"wall_time_s", "episode_time_s"})
WEIGHTS = ("policy.pt", "last_policy.pt")


@dataclass(frozen=True)
class Check:
    """One recorded file against its retraining."""

    name: str
    same: bool
    detail: str = ""


def verify_run(
    folder: Path, scratch: Path | None = None, restore_weights: bool = False
) -> list[Check]:
    """Retrain the run in ``folder`` (with the seeds of its batch) and compare; one
    :class:`Check` per recorded file. ``scratch``: where the retraining goes (a
    temporary folder, removed after). ``restore_weights``: a run whose weights were left
    out (:func:`slim_root`) gets the retrained ``policy.pt`` back when every file
    checks, its digest the recorded one (a "weights" check says so)."""
    return verify_runs([folder], scratch, restore_weights)[folder]


def verify_runs(
    folders: list[Path], scratch: Path | None = None, restore_weights: bool = False
) -> dict[Path, list[Check]]:
    """:func:`verify_run` for several runs, retraining each seed batch once: the runs
    of one batch (the same folder of seeds, configuration and ``seed_batch``) are
    checked against one retraining."""
    batches: dict[str, list[tuple[Path, dict]]] = {}
    for folder in folders:
        config = json.loads((folder / "config.json").read_text())
        shared = {k: v for k, v in config.items() if k != "seed"}
        key = json.dumps([str(folder.parent), shared], sort_keys=True)
        batches.setdefault(key, []).append((folder, config))
    checks: dict[Path, list[Check]] = {}
    for members in batches.values():
        checks.update(_verify_batch(members, scratch, restore_weights))
    return {folder: checks[folder] for folder in folders}


def _verify_batch(
    members: list[tuple[Path, dict]], scratch: Path | None, restore_weights: bool
) -> dict[Path, list[Check]]:
    """Retrain the batch the runs ``members`` (folder, config) belong to once and
    compare each of them."""
    from rampbench.seed_batch import train_seeds  # training's imports only when used

    config = members[0][1]
    batch = [int(s) for s in config.get("seed_batch", [config["seed"]])]
    validation = config["validation"]
    checks: dict[Path, list[Check]] = {}
    with tempfile.TemporaryDirectory(dir=scratch) as tmp:
        outs = [Path(tmp) / f"seed{s}" for s in batch]
        errors = train_seeds(
            config["method"], EnvSettings(**config["env_settings"]), outs, batch,
            episodes=int(config["episodes"]), variant=config["variant"] or None,
            profile=config["profile"], checkpoint_every=int(config["checkpoint_every"]),
            method_config=config["method_config"], validate_every=int(validation["every"]),
            validate_episodes=int(validation["episodes"]),
        )  # fmt: skip
        for folder, run_config in members:
            slot = batch.index(int(run_config["seed"]))
            again, error = outs[slot], errors[slot]
            if error is not None:
                checks[folder] = [Check("training", False, f"the retraining stopped: {error}")]
                continue
            found = [
                _rows(folder, again, "train_episodes.csv"),
                _rows(folder, again, "validation.csv"),
                _selection(folder, again),
                _weights(folder, again),
            ]
            if restore_weights and all(c.same for c in found):
                found.append(_restore(folder, again))
            checks[folder] = found + _code(run_config) + _kernels(run_config)
    return checks


def _code(config: dict) -> list[Check]:
    """Which code trained the run, where it is not the code retraining it (a note)."""
    trained_at, now = config.get("git_commit", ""), git_commit()
    if trained_at == now and not config.get("resumes"):
        return []
    resumed = [r.get("git_commit", "") for r in config.get("resumes", [])]
    return [Check("code", trained_at == now and all(c == now for c in resumed),
                  f"trained at {trained_at or '?'}"
                  + (f", resumed at {', '.join(resumed)}" if resumed else "")
                  + f"; retrained at {now or '?'}")]  # fmt: skip


def _kernels(config: dict) -> list[Check]:
    """Which CPU kernels trained the run, where they are not the retraining's (a note):
    under another instruction set the floats differ, so rows cannot match bit for bit."""
    import torch

    trained = config.get("versions", {}).get("torch_cpu_capability")
    now = torch.backends.cpu.get_cpu_capability()
    if trained == now:
        return []
    return [Check("kernels", False, f"trained with torch's {trained or 'unrecorded'} CPU "
                                    f"kernels; retrained with its {now}")]  # fmt: skip


def _rows(folder: Path, again: Path, name: str) -> Check:
    recorded, retrained = read_csv_rows(folder / name), read_csv_rows(again / name)
    if len(recorded) != len(retrained):
        return Check(name, False, f"{len(recorded)} rows recorded, {len(retrained)} retrained")
    for k, (a, b) in enumerate(zip(recorded, retrained, strict=True)):
        for column in a.keys() | b.keys():
            if column not in WALL_TIMES and not same_cell(a.get(column, ""), b.get(column, "")):
                return Check(name, False, f"row {k}, {column}: recorded {a.get(column)!r}, "
                                          f"retrained {b.get(column)!r}")  # fmt: skip
    return Check(name, True, f"{len(recorded)} rows")


def _selection(folder: Path, again: Path) -> Check:
    recorded = json.loads((folder / "selection.json").read_text())
    retrained = json.loads((again / "selection.json").read_text())
    recorded.pop("policy_sha256", None)  # compared with the weights
    retrained.pop("policy_sha256", None)
    if recorded != retrained:
        return Check("selection.json", False, f"recorded {recorded}, retrained {retrained}")
    return Check("selection.json", True, f"episode {recorded['episode']}")


def recorded_digest(folder: Path) -> str | None:
    """The sha256 of the run's selected weights: of ``policy.pt``, or the one its
    ``selection.json`` keeps when the weights were left out (None: neither)."""
    if (folder / "policy.pt").exists():
        return file_sha256(folder / "policy.pt")
    return json.loads((folder / "selection.json").read_text()).get("policy_sha256")


def _weights(folder: Path, again: Path) -> Check:
    recorded, retrained = recorded_digest(folder), file_sha256(again / "policy.pt")
    if recorded is None:
        return Check("policy.pt", False, "neither the weights nor their digest are recorded")
    if recorded == retrained:
        return Check("policy.pt", True, f"sha256 {recorded[:12]}")
    if recorded == _legacy_digest(again):
        return Check("policy.pt", True, f"sha256 {recorded[:12]} (written before 3f0a884)")
    return Check("policy.pt", False, f"sha256 recorded {recorded[:12]}, retrained {retrained[:12]}")


def _restore(folder: Path, again: Path) -> Check:
    """Write the retrained weights into a run that has none, when their digest is the
    recorded one (a note, as "code" is: whether it wrote them and why not)."""
    if (folder / "policy.pt").exists():
        return Check("weights", True, "kept: the run has its weights")
    if file_sha256(again / "policy.pt") != recorded_digest(folder):
        # the same weights in a file written before 3f0a884: other bytes than recorded
        return Check("weights", False, "not restored: the recorded digest is of another file")
    shutil.copyfile(again / "policy.pt", folder / "policy.pt")
    return Check("weights", True, "policy.pt restored from the retraining")


def _legacy_digest(run: Path) -> str:
    """The sha256 of a run's selected weights in the file a policy was written as before
    3f0a884 (each module's own ``state_dict``, an OrderedDict with torch's version
    metadata; since then every tensor is copied into a plain dict, ``own_storage``):
    the same weights, other bytes, so digests recorded before still check."""
    import tempfile

    from rampbench.agents.common import torch_save
    from rampbench.training import load_run

    agent, _ = load_run(run)
    blob = {"method": agent.name, "config": agent.config}
    blob.update({k: getattr(agent, k).state_dict() for k in agent.POLICY_MODULES})  # type: ignore[attr-defined]
    with tempfile.TemporaryDirectory() as scratch:
        torch_save(blob, Path(scratch) / "policy.pt")
        return file_sha256(Path(scratch) / "policy.pt")


def keeps_weights(
    seed: int, weights_bytes: int, keep_seeds: int, budget_mb: float | None = None
) -> bool:
    """Whether a finished run of ``seed`` keeps its weights in a lean results root: the
    seeds below ``keep_seeds`` do, as many as fit in ``budget_mb`` for their
    configuration on their scenario (every seed's file the size of this one: one
    architecture), and seed 0 whatever its size."""
    if seed >= keep_seeds:
        return False
    return seed == 0 or budget_mb is None or (seed + 1) * weights_bytes <= budget_mb * 1e6


def slim_root(
    root: Path, keep_seeds: int, weights_budget_mb: float | None = None
) -> tuple[list[Path], list[tuple[Path, str]]]:
    """Keep a results root small: every finished run under ``root/runs`` (its
    evaluation and every named condition's made) keeps its training and evaluation rows
    xz-compressed (rows compressed before with gzip stay so), drops its resume state
    (``resume_state.resume_folder``: a PER-HRL run's checkpoint holds its full replay buffer,
    some 470 MB, and a finished run resumes nothing) and its unselected weights, and
    leaves out its weights and its evaluation traces unless :func:`keeps_weights` (the
    weights' digest stays in ``selection.json``; a trace comes back from retrained
    weights and the seed); every finished reference evaluation keeps its rows
    compressed. The report and ``verify`` read every form. Returns (the runs slimmed,
    the runs kept as they are, with why)."""
    from rampbench.resume_state import drop_resume_state

    slimmed: list[Path] = []
    kept: list[tuple[Path, str]] = []
    for config_path in sorted((root / "runs").glob("*/*/seed*/config.json")):
        run, config = config_path.parent, json.loads(config_path.read_text())
        missing = [c for c in run_conditions(config["profile"])
                   if not (run / "conditions" / c / "eval_summary.json").exists()]  # fmt: skip
        if not (run / "DONE").exists():
            kept.append((run, "not finished"))
            continue
        if missing:
            kept.append((run, f"conditions to evaluate: {', '.join(missing)}"))
            continue
        # the unselected weights (git-ignored) and any resume state: a finished run reads
        # neither (runs trained before resume state left the run folder kept it there)
        local = [run / n for n in ("last_policy.pt", "checkpoint.pt", "best_policy.pt")]
        changed = any(p.exists() for p in local)
        for path in local:
            path.unlink(missing_ok=True)
        changed = drop_resume_state(run) or changed
        size = (run / "policy.pt").stat().st_size if (run / "policy.pt").exists() else 0
        keep = keeps_weights(int(config["seed"]), size, keep_seeds, weights_budget_mb)
        if not keep and (run / "traces").is_dir():  # a full folder's traces only: the
            shutil.rmtree(run / "traces")  # figure reads the first seeds' (fig5_traces)
            changed = True
        if not keep and any((run / n).exists() for n in WEIGHTS):
            selection = json.loads((run / "selection.json").read_text())
            if "policy_sha256" not in selection:  # a run trained before digests were kept
                selection["policy_sha256"] = file_sha256(run / "policy.pt")
                write_json(run / "selection.json", selection, sort_keys=True)
            for name in WEIGHTS:
                (run / name).unlink(missing_ok=True)
            changed = True
        rows = [run / "train_episodes.csv", run / "eval_episodes.csv",
                *(c.with_name("eval_episodes.csv")
                  for c in sorted((run / "conditions").glob("*/eval_summary.json")))]  # fmt: skip
        changed = any([compress_rows(path) for path in rows]) or changed
        if changed:
            slimmed.append(run)
    for summary in sorted((root / "reference").glob("*/*/*/eval_summary.json")):
        compress_rows(summary.with_name("eval_episodes.csv"))
    return slimmed, kept
