"""Shared fixtures and hypothesis settings for the test suite."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import mdtraj as md
import pytest
from hypothesis import HealthCheck, settings

DATA = Path(__file__).resolve().parents[1] / "data"

# Numba compiles on first call, so the first example of a test can be slow:
# no deadline. The CI profile runs a fixed, derandomised set of examples so a
# run never flakes and its length is predictable.
settings.register_profile(
    "ci",
    deadline=None,
    max_examples=200,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", deadline=None, max_examples=100)
settings.load_profile("ci")


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return DATA


def load_quietly(*args, **kwargs) -> md.Trajectory:
    """``mdtraj.load`` without its warnings (dummy CRYST1 records, missing netCDF4)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return md.load(*args, **kwargs)


def run_cli(*argv, cwd=None, without=()):
    """Run ``torsionkit ARGV`` in a subprocess: (exit status, stdout, stderr).

    `without` names modules the subprocess cannot import, as if they were not
    installed, so the messages for a missing optional package are tested
    whatever this machine has.
    """
    env = None
    with tempfile.TemporaryDirectory() as shim:
        if without:
            # A None entry in sys.modules makes `import X` fail and find_spec(X) None.
            Path(shim, "sitecustomize.py").write_text(
                f"import sys\nsys.modules.update(dict.fromkeys({list(without)!r}))\n"
            )
            env = dict(os.environ)
            env["PYTHONPATH"] = os.pathsep.join(filter(None, [shim, env.get("PYTHONPATH")]))
        done = subprocess.run(
            [sys.executable, "-m", "torsionkit.cli", *map(str, argv)],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=cwd,
            env=env,
        )
    return done.returncode, done.stdout, done.stderr


def one_error_line(stderr: str) -> str:
    """The one line of a command's error; fails if there are more, or a traceback."""
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    return lines[0]


def loopback_cluster():
    """A real Dask cluster as a user would start one: 2 single-thread worker processes on
    127.0.0.1, no dashboard. The caller closes it."""
    distributed = pytest.importorskip("distributed")
    return distributed.LocalCluster(
        n_workers=2,
        processes=True,
        threads_per_worker=1,
        host="127.0.0.1",
        dashboard_address=None,
    )


@pytest.fixture(autouse=True)
def ctrl_c_not_ignored():
    """Ctrl-C raises in every test, and in the commands started, even under a shell that ignores it.

    A background job of a shell without job control starts with SIGINT
    ignored, and torsionkit (like Python) leaves an ignored signal ignored.
    """
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        yield
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    else:
        yield
