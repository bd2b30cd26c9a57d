"""Process settings (rampbench.runtime): the allocator keeps freed memory, on request.

What the setting saves is measured, not tested (``benchmarks/training_speed.py``): page
faults depend on glibc's adaptive thresholds and on what else the process allocated, so
a fault count is no stable test. The tests check that the settings take, once per
process, and that the opt-out leaves glibc alone."""

import os
import subprocess
import sys

import pytest

CHECK = (
    "import rampbench.runtime as r;"
    "first = r.keep_freed_memory();"
    "print(first, r.keep_freed_memory() == first)"
)


def _run(env_value: str | None) -> tuple[str, str]:
    env = dict(os.environ)
    env.pop("RAMPBENCH_KEEP_FREED_MEMORY", None)
    if env_value is not None:
        env["RAMPBENCH_KEEP_FREED_MEMORY"] = env_value
    out = subprocess.run([sys.executable, "-c", CHECK], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    took, same = out.stdout.split()
    return took, same


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_glibc_takes_the_settings_once_per_process_unless_opted_out():
    assert _run(None) == ("True", "True")  # glibc accepted both mallopt settings
    assert _run("0") == ("False", "True")
