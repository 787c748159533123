"""``torsionkit sample`` from the command line: outputs, restart, one-line errors."""

from __future__ import annotations

import subprocess
import sys

import mdtraj as md
import numpy as np
import pytest

from conftest import DATA
from torsionkit.cli import main

DIPEPTIDE = str(DATA / "dipeptide.pdb")


def test_sample_writes_trajectory_and_log(tmp_path, capsys):
    out, log = tmp_path / "s.dcd", tmp_path / "s.csv"
    code = main(["sample", DIPEPTIDE, "-o", str(out), "--steps", "2000", "--stride", "100",
                 "--seed", "0", "--log", str(log), "--no-progress"])  # fmt: skip
    assert code == 0
    traj = md.load(str(out), top=DIPEPTIDE)
    assert traj.n_frames == 20
    rows = np.loadtxt(log, delimiter=",", skiprows=1)
    assert rows.shape == (20, 5)
    assert rows[:, 0].tolist() == list(range(100, 2001, 100))
    assert "wrote 20 frames" in capsys.readouterr().out


def test_same_seed_same_file_and_restart_continues(tmp_path):
    a, b = tmp_path / "a.xtc", tmp_path / "b.xtc"
    base = ["sample", DIPEPTIDE, "--steps", "3000", "--seed", "5", "--no-progress"]
    assert main([*base, "-o", str(a)]) == 0
    assert main([*base, "-o", str(b), "--checkpoint", str(tmp_path / "c.npz")]) == 0
    assert a.read_bytes() == b.read_bytes()
    # The checkpoint is at the end: restarting to more steps continues the run.
    more = tmp_path / "more.xtc"
    cmd = ["sample", DIPEPTIDE, "-o", str(more), "--steps", "4000", "--seed", "5", "--no-progress",
           "--restart", str(tmp_path / "c.npz")]  # fmt: skip
    assert main(cmd) == 0
    assert md.load(str(more), top=DIPEPTIDE).n_frames == 10


def test_replica_exchange_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "pt.pdb"
    code = main(["sample", DIPEPTIDE, "-o", str(out), "--steps", "1000", "--stride", "500",
                 "--temperatures", "300", "400", "--seed", "1", "--no-progress"])  # fmt: skip
    assert code == 0
    assert md.load(str(out)).n_frames == 2
    assert "exchange acceptance" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["-o", "x.abc"], "mdtraj cannot write format"),
        (["-o", "x.dcd", "--temperature", "-5"], "temperature must be a positive"),
        (["-o", "x.dcd", "--steps", "-1"], "argument --steps: must be at least 0, got -1"),
        (["-o", "x.dcd", "--restart", "nothere.npz"], "restart file 'nothere.npz' does not exist"),
        (["-o", "x.dcd", "--temperatures", "300"], "at least two"),
        (["-o", "missing_dir/x.dcd"], "does not exist"),
        (["-o", "x.dcd", "--shear", "nan"], "--shear must be a weight >= 0, got nan"),
        (["-o", "x.dcd", "--steps", "200", "--stride", "500"], "stores no frame"),
        (["-o", "x.dcd", "--steps", "0"], "stores no frame"),
        (["-o", "x.dcd", "--steps", "100000000000000000000"], "argument --steps: must be at most"),
    ],
)
def test_errors_are_one_line_exit_2(tmp_path, extra, message):
    done = subprocess.run(
        [sys.executable, "-m", "torsionkit.cli", "sample", DIPEPTIDE, *extra, "--no-progress"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], done.stderr
    assert [p.name for p in tmp_path.iterdir()] == []


def test_missing_input_is_named(tmp_path, capsys):
    assert main(["sample", str(tmp_path / "none.pdb"), "-o", str(tmp_path / "o.dcd")]) == 2
    assert "none.pdb" in capsys.readouterr().err
