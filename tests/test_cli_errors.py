"""The command line tells bad input (exit 2, one line) from a bug (exit 3, traceback saved)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import torsionkit.geometry
from torsionkit.cli import main
from torsionkit.errors import InputError, TorsionkitError

from conftest import DATA  # isort: skip

PROTEIN = str(DATA / "protein.pdb")


def test_library_errors_are_both_torsionkit_and_builtin_errors():
    assert issubclass(InputError, ValueError)
    assert issubclass(InputError, TorsionkitError)
    with pytest.raises(ValueError, match="quartets"):
        torsionkit.compute_dihedrals(np.zeros((1, 4, 3)), [[0, 1, 2, 9]])


def test_library_error_is_one_line_exit_2(capsys):
    code = main(["set", PROTEIN, "--torsion", "0,1,2,999999", "--angle", "60", "-o", "x.pdb"])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    assert err.startswith("torsionkit set: error:")
    assert "Traceback" not in err


def _boom(*args, **kwargs):
    raise ZeroDivisionError("injected")


def test_internal_error_is_exit_3_with_saved_traceback(capsys, monkeypatch, tmp_path):
    monkeypatch.setattr(torsionkit.geometry, "compute_dihedrals", _boom)
    monkeypatch.setattr(torsionkit, "compute_dihedrals", _boom)
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr("tempfile.tempdir", None)
    code = main(["torsions", PROTEIN])
    err = capsys.readouterr().err
    assert code == 3
    assert len(err.strip().splitlines()) == 1, err
    assert "internal error: ZeroDivisionError: injected" in err
    saved = re.search(r"traceback saved to (\S+);", err).group(1)
    text = Path(saved).read_text()
    assert "Traceback (most recent call last)" in text
    assert "ZeroDivisionError: injected" in text


def test_internal_error_with_debug_prints_the_traceback(capsys, monkeypatch):
    monkeypatch.setattr(torsionkit.geometry, "compute_dihedrals", _boom)
    monkeypatch.setattr(torsionkit, "compute_dihedrals", _boom)
    code = main(["--debug", "torsions", PROTEIN])
    err = capsys.readouterr().err
    assert code == 3
    assert "Traceback (most recent call last)" in err
    assert "ZeroDivisionError: injected" in err
