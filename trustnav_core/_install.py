"""Installation check shown in the first cell of the book (the habit of rlabbe's Kalman book)."""

from __future__ import annotations

import importlib
import importlib.metadata
import sys

# module name -> (distribution name in requirements.txt, minimum version)
REQUIRED = {
    "torch": ("torch", "2.2"),
    "numpy": ("numpy", "1.26"),
    "scipy": ("scipy", "1.11"),
    "pymunk": ("pymunk", "6.6"),
    "gymnasium": ("gymnasium", "1.0"),
    "filterpy": ("filterpy", "1.4.5"),
    "matplotlib": ("matplotlib", "3.8"),
}

FIX = "Fix: from the repository root run  python3 -m venv .venv && .venv/bin/pip install -r requirements.txt"


def _version_tuple(version: str) -> tuple[int, ...]:
    parts = []
    for piece in version.split("+")[0].split("."):
        digits = "".join(ch for ch in piece if ch.isdigit())
        if not digits:
            break
        parts.append(int(digits))
    return tuple(parts)


def check_installation(verbose: bool = True) -> dict[str, str]:
    """Import every dependency and check its version; raise ``ImportError`` with the fix if not.

    Returns ``{module: version}``. With ``verbose`` prints one line per package.
    """
    if sys.version_info < (3, 10):
        raise ImportError(f"trustnav needs Python >= 3.10, this is {sys.version.split()[0]}. {FIX}")
    versions: dict[str, str] = {}
    problems: list[str] = []
    for module, (dist, minimum) in REQUIRED.items():
        try:
            mod = importlib.import_module(module)
        except ImportError as err:
            problems.append(f"{dist} is not installed ({err})")
            continue
        try:
            version = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            version = getattr(mod, "__version__", "0")
        versions[module] = version
        if _version_tuple(version) < _version_tuple(minimum):
            problems.append(f"{dist} {version} is older than the required {minimum}")
    if problems:
        raise ImportError("; ".join(problems) + ". " + FIX)
    if verbose:
        for module, version in versions.items():
            print(f"{module:<11} {version}")
        import torch

        print(f"{'cuda':<11} {'available' if torch.cuda.is_available() else 'not used (CPU is all the book needs)'}")
    return versions
