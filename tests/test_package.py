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
