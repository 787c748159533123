"""MMFF94 parameters from RDKit, held to RDKit's own MMFF energies term by term.

RDKit's force field is built with one term switched on at a time; the numpy
reference (tests/reference_mmff.py) evaluates the same term from torsionkit's
parameter structure. Both see the same conformations: the CDK2 ligands of
data/cdk2.sdf, then random rigid turns of their rotatable bonds.
"""

from __future__ import annotations

import numpy as np
import pytest

Chem = pytest.importorskip("rdkit.Chem")
from rdkit.Chem import AllChem, rdForceFieldHelpers  # noqa: E402

from reference_mmff import mmff_terms  # noqa: E402
from torsionkit.errors import InputError, InputTypeError  # noqa: E402
from torsionkit.forcefield.mmff import MMFFParameters, mmff94_parameters  # noqa: E402
from torsionkit.topology.rdkit import from_rdkit  # noqa: E402

KCAL = 4.184
TERMS = ("torsion", "vdw", "electrostatic")
SETTINGS = [
    ("MMFF94", "constant", 1.0),
    ("MMFF94", "distance", 1.0),
    ("MMFF94s", "constant", 1.0),
    ("MMFF94s", "distance", 4.0),
]
# A rotatable bond: single, not in a ring, both ends with another heavy neighbour... or H
_ROTATABLE = Chem.MolFromSmarts("[!D1&!$(*#*)]-&!@[!D1&!$(*#*)]")


@pytest.fixture(scope="module")
def cdk2(data_dir):
    mols = []
    for mol in Chem.SDMolSupplier(str(data_dir / "cdk2.sdf"), removeHs=False):
        assert mol is not None
        mol = Chem.AddHs(mol, addCoords=True)
        if len(Chem.GetMolFrags(mol)) == 1:
            mols.append(mol)
    assert len(mols) >= 20
    return mols


def _rdkit_term(mol, variant, dielectric, constant, term):
    """RDKit's MMFF force field with only `term` on."""
    props = rdForceFieldHelpers.MMFFGetMoleculeProperties(mol, mmffVariant=variant)
    props.SetMMFFDielectricModel(1 if dielectric == "constant" else 2)
    props.SetMMFFDielectricConstant(constant)
    for name in ("Bond", "Angle", "StretchBend", "Oop", "Torsion", "VdW", "Ele"):
        getattr(props, f"SetMMFF{name}Term")(False)
    getattr(
        props,
        {"torsion": "SetMMFFTorsionTerm", "vdw": "SetMMFFVdWTerm"}.get(term, "SetMMFFEleTerm"),
    )(True)
    return rdForceFieldHelpers.MMFFGetMoleculeForceField(mol, props)


def _side(mol, j, k):
    """Atoms reached from k without crossing j-k (k included)."""
    seen, todo = {k}, [k]
    while todo:
        a = todo.pop()
        for nb in mol.GetAtomWithIdx(a).GetNeighbors():
            b = nb.GetIdx()
            if b not in seen and not (a == k and b == j):
                seen.add(b)
                todo.append(b)
    return np.array(sorted(seen - {k}), dtype=np.int64)


def _turn(xyz, j, k, atoms, angle):
    """Rodrigues rotation of `atoms` about the axis j -> k by `angle` radians."""
    axis = xyz[k] - xyz[j]
    axis = axis / np.linalg.norm(axis)
    p = xyz[atoms] - xyz[k]
    c, s = np.cos(angle), np.sin(angle)
    rotated = p * c + np.cross(axis, p) * s + np.outer(p @ axis, axis) * (1 - c)
    out = xyz.copy()
    out[atoms] = rotated + xyz[k]
    return out


def _conformations(mol, rng, n_moves):
    """The start conformation and `n_moves` cumulative random torsion turns (Angstrom)."""
    xyz = mol.GetConformer().GetPositions()
    bonds = [(j, k) for j, k in mol.GetSubstructMatches(_ROTATABLE)]
    frames = [xyz]
    for _ in range(n_moves if bonds else 0):
        j, k = bonds[rng.integers(len(bonds))]
        xyz = _turn(xyz, j, k, _side(mol, j, k), rng.uniform(-np.pi, np.pi))
        frames.append(xyz)
    return frames


@pytest.mark.parametrize(("variant", "dielectric", "constant"), SETTINGS)
def test_energy_changes_match_rdkit_term_by_term(cdk2, variant, dielectric, constant):
    rng = np.random.default_rng(20240611)
    n_compared = 0
    for mol in cdk2:
        params = mmff94_parameters(mol, variant, dielectric, constant)
        forcefields = {t: _rdkit_term(mol, variant, dielectric, constant, t) for t in TERMS}
        frames = _conformations(mol, rng, n_moves=6)
        ours = [mmff_terms(params, f * 0.1) for f in frames]
        theirs = [
            {t: ff.CalcEnergy(f.ravel().tolist()) * KCAL for t, ff in forcefields.items()}
            for f in frames
        ]
        for term in TERMS:
            e_ours = np.array([e[term] for e in ours])
            e_theirs = np.array([e[term] for e in theirs])
            # absolute energies agree (same terms, same pairs) ...
            np.testing.assert_allclose(e_ours, e_theirs, rtol=1e-6, atol=1e-7, err_msg=term)
            # ... and so do the changes under the moves, relative to their size
            d_ours, d_theirs = e_ours[1:] - e_ours[0], e_theirs[1:] - e_theirs[0]
            scale = np.maximum(np.abs(d_theirs), 1e-3 * max(1.0, abs(e_theirs[0])))
            assert np.all(np.abs(d_ours - d_theirs) <= 1e-6 * scale), (term, d_ours, d_theirs)
        n_compared += len(frames) > 1
    assert n_compared >= 20


def test_parameters_in_torsionkit_units(cdk2):
    mol = cdk2[0]
    params = mmff94_parameters(mol)
    props = rdForceFieldHelpers.MMFFGetMoleculeProperties(Chem.Mol(mol))
    n = mol.GetNumAtoms()
    assert isinstance(params, MMFFParameters)
    assert params.charges.shape == params.atom_types.shape == params.type_index.shape == (n,)
    np.testing.assert_allclose(params.charges, [props.GetMMFFPartialCharge(i) for i in range(n)])
    i, j = 0, n - 1
    r, e = params.vdw_pair(i, j)
    _, _, r_rd, e_rd = props.GetMMFFVdWParams(i, j)
    assert r == pytest.approx(r_rd / 10) and e == pytest.approx(e_rd * KCAL)
    q = params.torsions[0]
    _, *v = props.GetMMFFTorsionParams(mol, *(int(a) for a in q))
    np.testing.assert_allclose(params.torsion_v[0], np.array(v) * KCAL)
    assert params.electrostatic_exponent == 1 and params.electrostatic_buffer == 0.005
    assert params.electrostatic_constant == pytest.approx(332.0716 * KCAL / 10)
    assert mmff94_parameters(mol, dielectric="distance").electrostatic_constant == pytest.approx(
        332.0716 * KCAL / 100
    )
    # the caller's molecule is not changed by MMFF's aromaticity perception
    assert Chem.MolToSmiles(mol) == Chem.MolToSmiles(cdk2[0])


def test_vdw_tables_hold_for_every_pair(cdk2):
    mol = cdk2[5]
    params = mmff94_parameters(mol)
    props = rdForceFieldHelpers.MMFFGetMoleculeProperties(Chem.Mol(mol))
    for i in range(mol.GetNumAtoms()):
        for j in range(i + 1, mol.GetNumAtoms()):
            _, _, r, e = props.GetMMFFVdWParams(i, j)
            assert params.vdw_pair(i, j) == pytest.approx((r / 10, e * KCAL), rel=1e-12)


def test_molecule_from_rdkit_gives_the_same_parameters(cdk2):
    mol = cdk2[3]
    _, molecule = from_rdkit(mol)
    a, b = mmff94_parameters(mol, "MMFF94s"), mmff94_parameters(molecule, "MMFF94s")
    np.testing.assert_array_equal(a.torsions, b.torsions)
    np.testing.assert_array_equal(a.charges, b.charges)
    np.testing.assert_array_equal(a.pairs14, b.pairs14)


def _embedded(smiles):
    mol = Chem.AddHs(Chem.MolFromSmiles(smiles))
    AllChem.EmbedMolecule(mol, randomSeed=7)
    return mol


def test_boronic_acid_is_refused_naming_the_boron():
    with pytest.raises(InputError, match=r"MMFF94 cannot type atom 1 \(B\)"):
        mmff94_parameters(_embedded("OB(O)c1ccccc1"))


def test_metal_is_refused_naming_the_metal():
    with pytest.raises(ValueError, match=r"cannot type atom 0 \(Pt\)"):
        mmff94_parameters(Chem.AddHs(Chem.MolFromSmiles("[Pt](Cl)(Cl)(N)N")), "MMFF94s")


def test_bad_arguments():
    mol = _embedded("CCO")
    with pytest.raises(InputError, match="variant"):
        mmff94_parameters(mol, variant="MMFF95")
    with pytest.raises(InputError, match="dielectric must be"):
        mmff94_parameters(mol, dielectric="vacuum")
    with pytest.raises(InputError, match="positive"):
        mmff94_parameters(mol, dielectric_constant=0.0)
    with pytest.raises(InputTypeError):
        mmff94_parameters(mol, dielectric_constant="4")
    with pytest.raises(InputTypeError, match="RDKit Mol"):
        mmff94_parameters("CCO")
    with pytest.raises(InputError, match="explicit hydrogens"):
        mmff94_parameters(Chem.MolFromSmiles("CCO"))


def test_molecule_without_rdkit_chemistry_is_refused(data_dir):
    import mdtraj as md

    from torsionkit import Molecule

    traj = md.load(str(data_dir / "ligands" / "aspirin.pdb"))
    with pytest.raises(InputError, match="from_rdkit"):
        mmff94_parameters(Molecule.from_trajectory(traj))


@pytest.mark.parametrize(
    "smiles",
    [
        "CC#CC(C)C1CC1",  # alkyne: no torsion about bonds to sp atoms; cyclopropane
        "N#Cc1ccccc1CC(=O)[O-]",  # nitrile, carboxylate
        "C=C=CCO",  # allene: sp centre
        "C[N+](C)(C)CC(=O)N1CCC1",  # ammonium, amide, four-membered ring
        "O=[N+]([O-])c1ccc(S(=O)(=O)N)cc1",  # nitro, sulfonamide
    ],
)
@pytest.mark.parametrize(("variant", "dielectric", "constant"), SETTINGS[::3])
def test_special_groups_match_rdkit(smiles, variant, dielectric, constant):
    mol = _embedded(smiles)
    params = mmff94_parameters(mol, variant, dielectric, constant)
    xyz = mol.GetConformer().GetPositions()
    ours = mmff_terms(params, xyz * 0.1)
    for term in TERMS:
        ff = _rdkit_term(mol, variant, dielectric, constant, term)
        theirs = ff.CalcEnergy(xyz.ravel().tolist()) * KCAL
        assert ours[term] == pytest.approx(theirs, rel=1e-6, abs=1e-7), term


def test_fragments_all_count():
    # RDKit drops pairs between fragments by default; torsionkit counts every pair
    mol = _embedded("CC(=O)[O-].[NH4+]")
    params = mmff94_parameters(mol)
    xyz = mol.GetConformer().GetPositions()
    ours = mmff_terms(params, xyz * 0.1)["electrostatic"]
    props = rdForceFieldHelpers.MMFFGetMoleculeProperties(mol)
    for name in ("Bond", "Angle", "StretchBend", "Oop", "Torsion", "VdW"):
        getattr(props, f"SetMMFF{name}Term")(False)
    ff = rdForceFieldHelpers.MMFFGetMoleculeForceField(
        mol, props, ignoreInterfragInteractions=False
    )
    assert ours == pytest.approx(ff.CalcEnergy(xyz.ravel().tolist()) * KCAL, rel=1e-6)


# ------------------------------------------------- torsionkit's kernels under MMFF94


def _kernel_terms(ff, frames_angstrom):
    """Torsion, vdW and electrostatic energies (kJ/mol) of torsionkit's kernels, per frame."""
    xyz = np.array(frames_angstrom, dtype=np.float64) * 0.1
    c = ff.components(xyz)
    return {
        "torsion": c["torsion"],
        "vdw": c["lj"] + c["lj14"],
        "electrostatic": c["coulomb"] + c["coulomb14"],
    }


@pytest.mark.parametrize(("variant", "dielectric", "constant"), SETTINGS)
def test_forcefield_mmff94_kernels_match_rdkit_term_by_term(cdk2, variant, dielectric, constant):
    import torsionkit as tk

    rng = np.random.default_rng(7)
    n_compared = 0
    for mol in cdk2:
        ff = tk.ForceField.mmff94(mol, variant, dielectric, constant)
        forcefields = {t: _rdkit_term(mol, variant, dielectric, constant, t) for t in TERMS}
        frames = _conformations(mol, rng, n_moves=6)
        ours = _kernel_terms(ff, frames)
        for term in TERMS:
            theirs = np.array([forcefields[term].CalcEnergy(f.ravel().tolist()) for f in frames])
            theirs *= KCAL
            np.testing.assert_allclose(ours[term], theirs, rtol=1e-6, atol=1e-7, err_msg=term)
            d_ours, d_theirs = ours[term][1:] - ours[term][0], theirs[1:] - theirs[0]
            scale = np.maximum(np.abs(d_theirs), 1e-3 * max(1.0, abs(theirs[0])))
            assert np.all(np.abs(d_ours - d_theirs) <= 1e-6 * scale), (term, d_ours, d_theirs)
        n_compared += len(frames) > 1
    assert n_compared >= 20


def test_forcefield_mmff94_takes_the_molecule_from_rdkit(cdk2):
    import torsionkit as tk

    traj, molecule = tk.from_rdkit(cdk2[3])
    a = tk.ForceField.mmff94(cdk2[3]).energy(traj)
    b = tk.ForceField.mmff94(molecule).energy(traj)
    np.testing.assert_array_equal(a, b)


def test_monte_carlo_move_changes_under_mmff94_equal_energy_differences(cdk2):
    import torsionkit as tk

    traj, molecule = tk.from_rdkit(cdk2[5])
    ff = tk.ForceField.mmff94(cdk2[5])
    run = tk.MonteCarlo(molecule, ff, seed=3).run(traj, 2_000, stride=50, progress=False)
    # the sampler's running energies (sums of its move changes) are the frames' energies
    np.testing.assert_allclose(run.energies, ff.energy(run.trajectory), rtol=0, atol=1e-3)
    assert 0.05 < run.acceptance < 0.95


def test_scan_under_mmff94_scores_each_point_as_the_forcefield_does(cdk2):
    import torsionkit as tk

    traj, molecule = tk.from_rdkit(cdk2[2])
    ff = tk.ForceField.mmff94(cdk2[2])
    rot = molecule.rotatable_torsions(exclude_hydrogen_rotors=True)
    res = tk.scan(traj[0], rot[0], spacing=30, forcefield=ff, molecule=molecule)
    np.testing.assert_allclose(res.energies, ff.energy(res.trajectory), rtol=2e-4, atol=1e-3)


def test_butane_under_mmff94_samples_the_boltzmann_distribution_of_rdkits_energies():
    """MC of n-butane's C-C-C-C torsion at 300 K against quadrature of RDKit's MMFF energies."""
    from rdkit.Chem import rdMolTransforms

    import torsionkit as tk
    from torsionkit.constants import MOLAR_GAS_CONSTANT

    butane = Chem.AddHs(Chem.MolFromSmiles("CCCC"))
    AllChem.EmbedMolecule(butane, randomSeed=42)
    traj, molecule = tk.from_rdkit(butane)
    ff = tk.ForceField.mmff94(butane)
    quartet = [0, 1, 2, 3]
    central = molecule.torsions([quartet], move="smaller")
    mc = tk.MonteCarlo(molecule, ff, temperature=300.0, torsions=central, step=180.0, seed=11)
    run = mc.run(traj, n_steps=400_000, stride=4, progress=False)
    phi = tk.compute_dihedrals(run.trajectory, [quartet])[:, 0]

    # RDKit's own (full) MMFF energy on a fine grid of the same rigid turn
    grid = np.arange(-180.0, 180.0, 0.5) + 0.25
    props = rdForceFieldHelpers.MMFFGetMoleculeProperties(butane)
    energies = []
    for angle in grid:
        turned = Chem.Mol(butane)
        conf = turned.GetConformer()
        rdMolTransforms.SetDihedralDeg(conf, *quartet, float(angle))
        rd = rdForceFieldHelpers.MMFFGetMoleculeForceField(turned, props)
        energies.append(rd.CalcEnergy(conf.GetPositions().ravel().tolist()) * KCAL)
    weights = np.exp(-(np.array(energies) - min(energies)) / (MOLAR_GAS_CONSTANT * 300.0))
    weights /= weights.sum()

    trans_exact = weights[np.abs(grid) > 120.0].sum()
    trans_mc = np.mean(np.abs(phi) > 120.0)
    assert 0.3 < trans_exact < 0.95  # both gauche and trans wells are populated
    assert abs(trans_mc - trans_exact) < 0.01, (trans_mc, trans_exact)
    edges = np.linspace(-180.0, 180.0, 37)
    p = np.histogram(phi, edges)[0] / phi.size
    q = np.histogram(grid, edges, weights=weights)[0]
    m = 0.5 * (p + q)

    def kl(a):
        return np.sum(np.where(a > 0, a * np.log(np.where(a > 0, a, 1.0) / m), 0.0))

    assert 0.5 * (kl(p) + kl(q)) < 2e-3  # Jensen-Shannon divergence, nats


# --------------------------------------- the Monte Carlo loop's fast path under MMFF94


def _largest(cdk2):
    return max(cdk2, key=lambda m: m.GetNumAtoms())


@pytest.mark.parametrize(("variant", "dielectric", "constant"), SETTINGS)
def test_one_torsion_steps_under_mmff_match_the_reference_energy_changes(
    cdk2, variant, dielectric, constant
):
    # The loop's one-torsion step (pair cache of buffered 14-7 + buffered
    # Coulomb, crossing 1-4 exceptions and torsions) against the numpy
    # reference of tests/reference_mmff.py, step by step (see the helper).
    import torsionkit as tk
    from test_paircache import check_steps_against_reference
    from torsionkit.kernels import montecarlo as kmc

    mol = _largest(cdk2)
    traj, molecule = tk.from_rdkit(mol)
    ff = tk.ForceField.mmff94(mol, variant, dielectric, constant)
    reference = mmff94_parameters(mol, variant, dielectric, constant)

    def energy(xyz):
        return sum(mmff_terms(reference, xyz).values())

    ts = molecule.rotatable_torsions(move="smaller")
    xyz = traj.xyz[0].astype(np.float64)
    # The plan compiles MMFF's buffered exceptions into the fast step (the flag
    # an LJ run leaves None).
    offsets = np.arange(len(ts) + 1, dtype=np.int64)
    assert kmc.plan(ff.kernel_params(), molecule.n_atoms, offsets)[-1] is True
    check_steps_against_reference(ff.kernel_params(), energy, xyz, ts, n_steps=160)


@pytest.mark.parametrize("dielectric", ["constant", "distance"])
def test_mmff_chains_do_not_depend_on_the_chunking(cdk2, dielectric):
    # The pair cache is rebuilt at each chunk from the frame and must hold what
    # the accepted moves left in it, bit for bit: any split gives the same bits.
    import torsionkit as tk
    from torsionkit.kernels import montecarlo as kmc

    mol = _largest(cdk2)
    traj, molecule = tk.from_rdkit(mol)
    ff = tk.ForceField.mmff94(mol, dielectric=dielectric)
    params = ff.kernel_params()
    ts = molecule.rotatable_torsions(move="smaller")
    n_t, n_steps, stride = len(ts), 3000, 7
    comps = (np.arange(n_t, dtype=np.int64), np.ones(n_t), np.arange(n_t + 1, dtype=np.int64))
    cdf = np.arange(1, n_t + 1) / n_t
    steps = np.full(n_t, np.radians(40.0))
    randoms = np.random.default_rng(1).random((n_steps, 3))
    beta = 1.0 / (0.0083144626 * 300.0)

    def run(cuts):
        frame = traj.xyz[0].astype(np.float64)
        xyz = np.empty((n_steps // stride, traj.n_atoms, 3))
        energies = np.empty(n_steps // stride)
        att = np.zeros(n_t, np.int64)
        acc = np.zeros(n_t, np.int64)
        stored = 0
        for lo, hi in zip([0, *cuts], [*cuts, n_steps], strict=True):
            stored += kmc.run_chunk(
                params, frame, beta, ts.quartets, ts.moving, ts.offsets, ts.signs, *comps,
                cdf, steps, randoms[lo:hi], stride, lo, xyz[stored:], energies[stored:], att, acc,
            )  # fmt: skip
        return frame, xyz[:stored], energies[:stored], acc

    one = run([])
    assert 0.1 < one[3].sum() / n_steps < 0.9
    for cuts in ([1], [37, 38, 1000], [1500, 2999]):
        for a, b in zip(one, run(cuts), strict=True):
            np.testing.assert_array_equal(a, b)
    # the stored energies are the frames' total energies
    np.testing.assert_allclose(one[2], ff.energy(one[1]), rtol=1e-12)
