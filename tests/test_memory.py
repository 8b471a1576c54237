"""lrvq.memory: glibc keeps freed sampler activations mapped (or nothing happens elsewhere)."""

import os
import platform
import subprocess
import sys

import pytest

CODE = "from lrvq.memory import retain_freed_memory as r; print(r(), r())"


def _run(env_value: str | None) -> str:
    env = dict(os.environ)
    env.pop("LRVQ_KEEP_MEMORY", None)
    if env_value is not None:
        env["LRVQ_KEEP_MEMORY"] = env_value
    return subprocess.run([sys.executable, "-c", CODE], env=env, capture_output=True, text=True, check=True).stdout.split()


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc only")
def test_applied_once_on_glibc():
    assert _run(None) == ["True", "True"]


def test_switched_off_by_the_environment():
    assert _run("0") == ["False", "False"]
