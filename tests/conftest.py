import os

from rampbench.runtime import libm_transcendentals

# before any test module imports numpy: the same bits on every x86 machine
assert libm_transcendentals(), "numpy was imported before the tests' conftest"

# rgb_array rendering is offscreen already; SDL_VIDEODRIVER=dummy would make it black
os.environ.setdefault("MPLBACKEND", "Agg")

import atexit  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402

# the runs' resume state (resume_state.resume_folder) in a folder of this test process's own,
# never in the user's cache; subprocesses inherit it
os.environ["RAMPBENCH_RESUME_DIR"] = tempfile.mkdtemp(prefix="rampbench-resume-")
atexit.register(shutil.rmtree, os.environ["RAMPBENCH_RESUME_DIR"], ignore_errors=True)


import hashlib  # noqa: E402

import pytest  # noqa: E402

# a PER-HRL small enough for seconds-long runs
TINY = {"learning_starts": 16, "batch_size": 8, "buffer_size": 2000, "train_every": 1,
        "target_update": 5, "hidden": 16, "gat_dim": 8}  # fmt: skip


def checksums(folder) -> dict[str, str]:
    """sha256 of every file under ``folder``, by relative path."""
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="session")
def finished(tmp_path_factory):
    """A complete PER-HRL run (2 training, 2 evaluation episodes): cut-in/per-hrl/seed1."""
    from rampbench.config import EnvSettings
    from rampbench.runs import complete_run

    folder = tmp_path_factory.mktemp("runs") / "cut-in" / "per-hrl" / "seed1"
    complete_run("per-hrl", EnvSettings(scenario="cut-in"), folder, eval_episodes=2, seed=1,
                 episodes=2, method_config=TINY)  # fmt: skip
    return folder
