"""Package-level behaviour: installation check, CLI entry point, env registration hook."""

import subprocess
import sys

import pytest

import trustnav_core
from trustnav_core import cli


def test_check_installation_reports_versions():
    versions = trustnav_core.check_installation(verbose=False)
    assert {"torch", "numpy", "pymunk", "gymnasium", "filterpy"} <= set(versions)


def test_check_installation_names_the_fix(monkeypatch):
    from trustnav_core import _install

    monkeypatch.setitem(_install.REQUIRED, "no_such_module_xyz", ("no-such-dist", "1.0"))
    with pytest.raises(ImportError, match="pip install -r requirements.txt"):
        trustnav_core.check_installation(verbose=False)


def test_cli_without_command_prints_help(capsys):
    assert cli.main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_cli_version():
    out = subprocess.run([sys.executable, "-m", "trustnav_core.cli", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and trustnav_core.__version__ in out.stdout


def test_import_raises_glibc_malloc_thresholds_unless_the_user_set_them():
    """Importing the package keeps freed tensors in the process (trustnav_core._malloc): on glibc
    both mallopt calls succeed; a user's own MALLOC_*_ variable, or another platform, is left alone."""
    import ctypes
    import os

    from trustnav_core import _malloc

    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    code = "import trustnav_core._malloc as m; print(m.keep_freed_memory())"
    has_mallopt = sys.platform.startswith("linux") and hasattr(ctypes.CDLL(None), "mallopt")
    plain = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert plain.stdout.strip() == str(has_mallopt)
    mine = subprocess.run([sys.executable, "-c", code], env={**env, "MALLOC_ARENA_MAX": "2"},
                          capture_output=True, text=True, check=True)
    assert mine.stdout.strip() == "False"
    assert _malloc.MMAP_THRESHOLD_BYTES <= 32 * 2**20  # glibc refuses more on 64-bit systems
