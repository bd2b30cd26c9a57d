"""Process settings (rampbench.runtime): the allocator keeps freed memory, on request."""

import subprocess
import sys

import pytest

CHECK = (
    "import rampbench.runtime as r, resource, torch;"
    "torch.set_num_threads(1);"
    "ok = r.keep_freed_memory();"
    "x = torch.randn(256, 2, 17, 32);"
    "any(torch.relu(x) is None for _ in range(5));"
    "f = resource.getrusage(resource.RUSAGE_SELF).ru_minflt;"
    "any(torch.relu(x) is None for _ in range(50));"
    "print(ok, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f)"
)


def _run(env_value: str | None) -> tuple[bool, int]:
    import os

    env = dict(os.environ)
    env.pop("RAMPBENCH_KEEP_FREED_MEMORY", None)
    if env_value is not None:
        env["RAMPBENCH_KEEP_FREED_MEMORY"] = env_value
    out = subprocess.run([sys.executable, "-c", CHECK], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    ok, faults = out.stdout.split()
    return ok == "True", int(faults)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_freed_memory_is_reused_without_page_faults_unless_opted_out():
    """A 1.1 MB tensor allocated and freed 50 times: glibc's defaults map fresh pages for
    each (~270 faults each, 13 500 in all); kept, the pages are reused (about none on an
    idle machine; the kernel's proactive reclaim of cold pages adds some under load, so
    the bound is relative)."""
    kept, kept_faults = _run(None)
    opted_out, default_faults = _run("0")
    assert kept and not opted_out
    assert 4 * kept_faults < default_faults
