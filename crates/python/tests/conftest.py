"""Shared fixtures: the bundled data, the CLI to compare against, scratch folders."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[3]
DATA = ROOT / "data"


def cli_path() -> str:
    """The l0flow command to hold the package to: $L0FLOW_BIN (the cargo-built binary in
    CI), else the console script this package installed."""
    env = os.environ.get("L0FLOW_BIN")
    if env:
        return env
    here = Path(sys.executable).parent / "l0flow"
    if here.exists():
        return str(here)
    found = shutil.which("l0flow")
    assert found, "no l0flow command: set L0FLOW_BIN or install the package"
    return found


def run_cli(*args, check=True) -> subprocess.CompletedProcess:
    p = subprocess.run([cli_path(), "-q", *map(str, args)], capture_output=True, text=True)
    if check:
        assert p.returncode == 0, p.stderr
    return p


@pytest.fixture(scope="session")
def droplets():
    return DATA / "droplets" / "A", DATA / "droplets" / "B", DATA / "droplets" / "M"


@pytest.fixture(scope="session")
def cli_flows(tmp_path_factory, droplets):
    """The CLI's two flows of the bundled droplets pair (32^4), made once."""
    a, b, _ = droplets
    d = tmp_path_factory.mktemp("cli_flows")
    run_cli("register", a, b, "-o", d / "a2b.npz")
    run_cli("register", b, a, "-o", d / "b2a.npz")
    return d / "a2b.npz", d / "b2a.npz"


@pytest.fixture(scope="session")
def py_flows(droplets):
    import l0flow

    a, b, _ = droplets
    return l0flow.register(a, b), l0flow.register(b, a)


def npz_u(path) -> np.ndarray:
    with np.load(path) as z:
        return z["u"]
