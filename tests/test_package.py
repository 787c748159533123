"""The package module: public names imported on first use, the same names and objects as before."""

from __future__ import annotations

import subprocess
import sys

import pytest

import torsionkit as tk
from conftest import DATA

EXTRAS = ("rdkit", "openmm", "distributed", "matplotlib")


def _python(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_import_loads_neither_the_kernels_nor_the_optional_extras():
    out = _python(
        "import sys, torsionkit\n"
        f"print([m for m in {(*EXTRAS, 'numba', 'mdtraj', 'scipy')!r} if m in sys.modules])"
    )
    assert out == "[]"


def test_a_molecule_and_its_steric_model_load_neither_scipy_spatial_nor_sparse():
    # Their imports cost more than bonding the peptide's atoms and finding its
    # exclusions (numba itself imports the top of scipy).
    out = _python(
        "import sys, mdtraj, torsionkit as tk\n"
        f"mol = tk.Molecule.from_trajectory(mdtraj.load({str(DATA / 'peptide.pdb')!r}))\n"
        "tk.ForceField.steric(mol)\n"
        "print([m for m in ('scipy.spatial', 'scipy.sparse') if m in sys.modules])"
    )
    assert out == "[]"


def test_the_command_line_loads_no_optional_extra_before_a_command_needs_it():
    out = _python(
        "import sys\n"
        "from torsionkit.cli import build_parser\n"
        "build_parser()\n"
        f"print([m for m in {EXTRAS!r} if m in sys.modules])"
    )
    assert out == "[]"


def test_every_public_name_resolves_and_dir_lists_them():
    for name in tk.__all__:
        assert getattr(tk, name) is not None, name
    assert set(tk.__all__) <= set(dir(tk))
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        tk.not_a_name  # noqa: B018


@pytest.mark.parametrize(
    "first",
    [
        "import torsionkit.scan.grid",
        "import torsionkit.scan",
        "from torsionkit.scan import grid",
        "import torsionkit.prep",
        "import torsionkit.conformers.search",
        "from torsionkit import scan, prep, conformers",
        "import torsionkit.cli",
        "pass",
    ],
)
def test_functions_keep_their_names_over_subpackages_whatever_is_imported_first(first):
    out = _python(
        f"{first}\n"
        "import types, torsionkit as tk\n"
        "import torsionkit.scan.grid, torsionkit.prep, torsionkit.conformers\n"
        "from torsionkit.scan.api import scan\n"
        "from torsionkit.prep import prep\n"
        "from torsionkit.conformers import conformers\n"
        "import sys\n"
        "assert isinstance(sys.modules['torsionkit.scan'], types.ModuleType)\n"
        "print(tk.scan is scan, tk.prep is prep, tk.conformers is conformers,"
        " callable(tk.scan_grid))"
    )
    assert out == "True True True True"


def test_subpackages_stay_reachable_as_attributes():
    assert tk.sampling.MonteCarlo is tk.MonteCarlo
    assert tk.errors.InputError.__module__ == "torsionkit.errors"
    assert isinstance(tk.scan, type(tk.prep)) and tk.scan.__module__ == "torsionkit.scan.api"
