"""Force-field parameters as plain arrays, and the energy they give.

A :class:`ForceField` holds per-atom Lennard-Jones sigma and epsilon and
charges, the exceptions to the ordinary pair sum (excluded pairs and scaled
1-4 pairs, each with its own charge product, sigma and epsilon, exactly as
OpenMM's ``NonbondedForce`` exceptions), periodic torsion terms and CMAP
terms. Bonds and angles are left out on purpose: a rigid turn of one side of
a bond changes no bond length and no bond angle, so those terms are constant
under every torsion move and would only cost time.

Two ways to build one: :meth:`ForceField.steric`, the built-in default with
no extra dependency (UFF Lennard-Jones per element), and
:meth:`ForceField.from_openmm` / :meth:`ForceField.from_openmm_xml`, which
import a real force field from OpenMM (optional extra ``openmm``).
"""

from __future__ import annotations

import numpy as np

from torsionkit._validation import as_coordinates, describe
from torsionkit.constants import COULOMB_CONSTANT
from torsionkit.errors import InputError, InputTypeError
from torsionkit.forcefield.layout import PAIR_BUFFERED_14_7, EnergyParams, energy_params
from torsionkit.forcefield.steric import uff_sigma_epsilon
from torsionkit.kernels.energy import total as _energy

__all__ = ["COMPONENTS", "ONE_4PI_EPS0", "ForceField", "exclusion_pairs", "model_of"]

#: Coulomb's constant in kJ nm / (mol e^2), the value OpenMM 8 uses.
ONE_4PI_EPS0 = COULOMB_CONSTANT  # OpenMM's name for it

#: Names of the energy terms, in the order of :meth:`ForceField.components`.
COMPONENTS = ("lj", "coulomb", "lj14", "coulomb14", "torsion", "cmap")


def _float_array(value, name, shape0):
    array = np.ascontiguousarray(value, dtype=np.float64)
    if array.ndim != 1 or array.shape[0] != shape0:
        raise InputError(f"{name} must have shape ({shape0},), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = int(np.flatnonzero(~np.isfinite(array))[0])
        raise InputError(f"{name} must be finite, got {array[bad]} at index {bad}")
    return array


def _pairs_array(value, name, n_atoms, width):
    array = np.asarray(value if value is not None else np.zeros((0, width)))
    if array.size == 0:
        return np.zeros((0, width), dtype=np.int64)
    if not np.issubdtype(array.dtype, np.integer):
        raise InputTypeError(f"{name} must hold integer atom indices, got {describe(array)}")
    if array.ndim != 2 or array.shape[1] != width:
        raise InputError(f"{name} must have shape (n, {width}), got shape {array.shape}")
    bad = (array < 0) | (array >= n_atoms)
    if np.any(bad):
        row = int(np.argwhere(bad)[0][0])
        raise InputError(
            f"{name}[{row}] = {array[row].tolist()} holds an atom index out of range "
            f"for {n_atoms} atoms"
        )
    return np.ascontiguousarray(array, dtype=np.int64)


class ForceField:
    """Energy model for torsion moves: nonbonded pairs, exceptions, torsions, CMAP.

    Parameters
    ----------
    sigma, epsilon, charge : array_like, shape (n_atoms,)
        Lennard-Jones sigma (nm) and epsilon (kJ/mol), combined by the
        Lorentz-Berthelot rules (arithmetic sigma, geometric epsilon) as
        OpenMM's ``NonbondedForce``; charges in elementary charges.
    exceptions : array_like of int, shape (n_exceptions, 2), optional
        Pairs taken out of the ordinary pair sum. Each must be unique.
    exception_params : array_like, shape (n_exceptions, 3), optional
        Charge product (e^2), sigma (nm) and epsilon (kJ/mol) of each
        exception; all zero (the default) makes it a pure exclusion.
    torsions : array_like of int, shape (n_torsions, 4), optional
        Periodic torsion terms ``k (1 + cos(n phi - phase))``.
    torsion_params : array_like, shape (n_torsions, 3), optional
        Periodicity n, phase (degrees) and k (kJ/mol) of each torsion term.
    cmap : tuple, optional
        ``(maps, atoms, map_index)``: a list of square energy grids (kJ/mol,
        indexed [phi, psi] from -180 degrees in OpenMM's convention), atoms
        (n_cmap, 8) and the map of each term; see :meth:`from_openmm`.
    cutoff : float, optional
        Nonbonded cutoff in nm. ``None`` (default): every pair, plain Coulomb,
        as OpenMM's ``NoCutoff``. A number: pairs within it only, LJ and
        reaction-field Coulomb, as OpenMM's ``CutoffNonPeriodic``; exceptions
        always count in full.
    switch_distance : float, optional
        Start of the LJ switching function (nm), as OpenMM's
        ``setSwitchingDistance``; only with a cutoff.
    reaction_field_dielectric : float
        Dielectric beyond the cutoff (OpenMM's default 78.3).

    Raises
    ------
    TypeError, ValueError
        On arrays of the wrong type, shape, range, non-finite values, a pair
        listed twice, or a cutoff that is not positive.

    Notes
    -----
    Bonds and angles are not included: a rigid turn of one side of a bond
    changes neither, so they are constant under torsion moves. Energies are
    therefore relative, for comparing conformers of one molecule.
    """

    def __init__(
        self,
        sigma,
        epsilon,
        charge,
        exceptions=None,
        exception_params=None,
        torsions=None,
        torsion_params=None,
        cmap=None,
        *,
        cutoff=None,
        switch_distance=None,
        reaction_field_dielectric=78.3,
        coulomb=ONE_4PI_EPS0,
    ):
        sigma_arr = np.asarray(sigma)
        if sigma_arr.ndim != 1:
            raise InputError(f"sigma must be one-dimensional, got shape {sigma_arr.shape}")
        n = sigma_arr.shape[0]
        self.n_atoms = int(n)
        self.sigma = _float_array(sigma, "sigma", n)
        self.epsilon = _float_array(epsilon, "epsilon", n)
        self.charge = _float_array(charge, "charge", n)
        if np.any(self.sigma < 0) or np.any(self.epsilon < 0):
            raise InputError("sigma and epsilon must be non-negative")

        pairs = _pairs_array(exceptions, "exceptions", n, 2)
        if pairs.shape[0] and np.any(pairs[:, 0] == pairs[:, 1]):
            row = int(np.flatnonzero(pairs[:, 0] == pairs[:, 1])[0])
            raise InputError(f"exceptions[{row}] pairs atom {pairs[row, 0]} with itself")
        pairs = np.sort(pairs, axis=1)
        e = pairs.shape[0]
        if exception_params is None:
            exc = np.zeros((e, 3))
        else:
            exc = np.asarray(exception_params, dtype=np.float64)
            if exc.shape != (e, 3):
                raise InputError(f"exception_params must have shape ({e}, 3), got {exc.shape}")
        key = pairs[:, 0] * n + pairs[:, 1]
        _uniq, first, counts = np.unique(key, return_index=True, return_counts=True)
        if np.any(counts > 1):
            dup = pairs[first[np.flatnonzero(counts > 1)[0]]]
            raise InputError(f"exceptions list the pair {dup.tolist()} more than once")
        self.exceptions = pairs
        self.exception_charge_prod = _float_array(exc[:, 0], "exception charge products", e)
        self.exception_sigma = _float_array(exc[:, 1], "exception sigmas", e)
        self.exception_epsilon = _float_array(exc[:, 2], "exception epsilons", e)

        self.torsions = _pairs_array(torsions, "torsions", n, 4)
        t = self.torsions.shape[0]
        tp = np.zeros((t, 3)) if torsion_params is None else np.asarray(torsion_params, float)
        if tp.shape != (t, 3):
            raise InputError(f"torsion_params must have shape ({t}, 3), got {tp.shape}")
        self.torsion_periodicity = _float_array(tp[:, 0], "torsion periodicities", t)
        self.torsion_phase = _float_array(tp[:, 1], "torsion phases", t)
        self.torsion_k = _float_array(tp[:, 2], "torsion force constants", t)

        self._set_cmap(cmap, n)

        if cutoff is not None:
            cutoff = float(cutoff)
            if not (np.isfinite(cutoff) and cutoff > 0):
                raise InputError(f"cutoff must be a positive distance in nm, got {cutoff}")
        self.cutoff = cutoff
        if switch_distance is not None:
            if cutoff is None:
                raise InputError("switch_distance needs a cutoff")
            switch_distance = float(switch_distance)
            if not 0 <= switch_distance < cutoff:
                raise InputError(
                    f"switch_distance must be in [0, cutoff={cutoff}), got {switch_distance}"
                )
        self.switch_distance = switch_distance
        self.reaction_field_dielectric = float(reaction_field_dielectric)
        self.coulomb = float(coulomb)
        self._params = None
        # the pair form and its tables, for force fields other than LJ 12-6 + Coulomb
        self._pair_form: dict = {}

    def _set_cmap(self, cmap, n):
        if cmap is None:
            self.cmap_maps = []
            self.cmap_atoms = np.zeros((0, 8), dtype=np.int64)
            self.cmap_map = np.zeros(0, dtype=np.int64)
            return
        maps, atoms, map_index = cmap
        self.cmap_maps = [np.asarray(m, dtype=np.float64) for m in maps]
        for k, grid in enumerate(self.cmap_maps):
            if grid.ndim != 2 or grid.shape[0] != grid.shape[1] or grid.shape[0] < 2:
                raise InputError(f"CMAP map {k} must be a square grid, got shape {grid.shape}")
        self.cmap_atoms = _pairs_array(atoms, "CMAP atoms", n, 8)
        self.cmap_map = np.ascontiguousarray(map_index, dtype=np.int64).reshape(-1)
        if self.cmap_map.shape[0] != self.cmap_atoms.shape[0]:
            raise InputError("CMAP atoms and map indices differ in length")
        if self.cmap_map.size and (
            self.cmap_map.min() < 0 or self.cmap_map.max() >= len(self.cmap_maps)
        ):
            raise InputError(f"CMAP map index out of range for {len(self.cmap_maps)} maps")

    def __repr__(self) -> str:
        cut = "no cutoff" if self.cutoff is None else f"cutoff {self.cutoff} nm"
        form = "buffered 14-7 + buffered Coulomb" if self._pair_form else "LJ 12-6 + Coulomb"
        return (
            f"<ForceField ({form}): {self.n_atoms} atoms, {self.exceptions.shape[0]} exceptions, "
            f"{self.torsions.shape[0]} torsion terms, {self.cmap_atoms.shape[0]} CMAP terms, "
            f"{cut}>"
        )

    # ---------------------------------------------------------- constructors
    @classmethod
    def steric(
        cls,
        mol,
        charges=None,
        *,
        scale14_lj=0.5,
        scale14_coulomb=1.0 / 1.2,
        cutoff=None,
    ) -> ForceField:
        """The built-in default: UFF Lennard-Jones per element, no extra dependency.

        Each atom gets the nonbond distance x_i and well depth D_i of its
        element from the Universal Force Field, A. K. Rappé, C. J. Casewit,
        K. S. Colwell, W. A. Goddard III, W. M. Skiff, J. Am. Chem. Soc. 114,
        10024-10035 (1992), Table 1, as sigma = x_i / 2^(1/6) and epsilon =
        D_i. Pairs combine by the Lorentz-Berthelot rules of the kernels
        (UFF itself takes the geometric mean of x; the arithmetic mean is at
        most a few per cent larger for unlike elements). Atoms 1-2 and 1-3
        apart along bonds are excluded; 1-4 pairs are kept, scaled by
        `scale14_lj` (and their Coulomb by `scale14_coulomb`), the AMBER
        convention. Atoms with no known element (virtual sites, "X") get
        carbon's parameters so nothing can overlap them.

        Parameters
        ----------
        mol : torsionkit.Molecule
            Anything with ``topology`` (mdtraj.Topology), ``bonds`` (int
            (n_bonds, 2)) and ``n_atoms``.
        charges : array_like, shape (n_atoms,), optional
            Partial charges in e; none (zero) by default.
        scale14_lj, scale14_coulomb : float
            Factors on the 1-4 LJ epsilon and charge product.
        cutoff : float, optional
            Nonbonded cutoff in nm (reaction-field Coulomb); ``None`` sums
            every pair exactly. Large systems (~1e4 atoms and more) want one.

        Returns
        -------
        ForceField

        Raises
        ------
        TypeError, ValueError
            If `mol` lacks those attributes, a bond index is out of range,
            or `charges` has the wrong shape or is not finite.

        Notes
        -----
        Bonds and angles are not included (they do not change under
        torsion moves). The r^-12 wall makes overlapping atoms cost a large
        positive energy; pair distances are floored at 1e-3 nm, so even
        coincident atoms give a huge but finite energy, never NaN.
        """
        for attr in ("topology", "bonds", "n_atoms"):
            if not hasattr(mol, attr):
                raise InputTypeError(
                    f"mol must be a torsionkit.Molecule (with .{attr}), got {describe(mol)}"
                )
        n = int(mol.n_atoms)
        symbols = [
            atom.element.symbol if atom.element is not None else "" for atom in mol.topology.atoms
        ]
        if len(symbols) != n:
            raise InputError(f"mol.topology has {len(symbols)} atoms, mol.n_atoms is {n}")
        sigma, epsilon, _ = uff_sigma_epsilon(symbols)
        charge = np.zeros(n) if charges is None else _float_array(charges, "charges", n)
        bonds = _pairs_array(np.asarray(mol.bonds), "mol.bonds", n, 2)
        excluded, pairs14 = exclusion_pairs(n, bonds)
        ex_params = np.zeros((excluded.shape[0] + pairs14.shape[0], 3))
        a, b = pairs14[:, 0], pairs14[:, 1]
        rows = slice(excluded.shape[0], None)
        ex_params[rows, 0] = float(scale14_coulomb) * charge[a] * charge[b]
        ex_params[rows, 1] = 0.5 * (sigma[a] + sigma[b])
        ex_params[rows, 2] = float(scale14_lj) * np.sqrt(epsilon[a] * epsilon[b])
        return cls(
            sigma,
            epsilon,
            charge,
            np.concatenate([excluded, pairs14]),
            ex_params,
            cutoff=cutoff,
        )

    @classmethod
    def mmff94(
        cls,
        mol,
        variant: str = "MMFF94",
        dielectric: str = "constant",
        dielectric_constant: float = 1.0,
    ) -> ForceField:
        """MMFF94 or MMFF94s, typed and parametrised by RDKit, on torsionkit's kernels.

        The terms a torsion move changes, with RDKit's parameters and energies:
        torsions ``0.5 (V1 (1 + cos phi) + V2 (1 - cos 2 phi) + V3 (1 + cos 3 phi))``,
        buffered 14-7 van der Waals and buffered Coulomb
        ``332.0716 qi qj / (D (R + 0.05)^n)`` (Angstrom, kcal/mol; reported in
        kJ/mol), 1-2 and 1-3 pairs excluded, 1-4 van der Waals in full and
        1-4 electrostatics times 0.75, every other pair counted (no cutoff).
        Bond, angle, stretch-bend and out-of-plane terms do not change under a
        rigid torsion turn and are left out, so energies are those of RDKit's
        MMFF force field less a constant (see :mod:`torsionkit.forcefield.mmff`).

        Parameters
        ----------
        mol : rdkit.Chem.Mol or Molecule
            An RDKit molecule with explicit hydrogens, or a Molecule made by
            :func:`torsionkit.from_rdkit` (atoms in the same order).
        variant : {"MMFF94", "MMFF94s"}
        dielectric : {"constant", "distance"}
            Coulomb over R + 0.05 Angstrom (n = 1) or its square (n = 2).
        dielectric_constant : float, default 1.0
            D.

        Returns
        -------
        ForceField

        Raises
        ------
        MissingExtraError
            If RDKit is not installed (``pip install 'torsionkit[rdkit]'``).
        InputError
            If MMFF cannot type some atoms (they are named), or an argument is
            not one of its choices.
        InputTypeError
            If `mol` is neither an RDKit Mol nor a Molecule from RDKit.
        """
        from torsionkit.forcefield.mmff import mmff94_parameters

        p = mmff94_parameters(
            mol, variant=variant, dielectric=dielectric, dielectric_constant=dielectric_constant
        )
        charge = p.charges
        excluded = np.asarray(p.excluded, dtype=np.int64).reshape(-1, 2)
        pairs14 = np.asarray(p.pairs14, dtype=np.int64).reshape(-1, 2)
        ti = p.type_index
        exc_14 = np.column_stack(
            [
                p.scale14_electrostatic * charge[pairs14[:, 0]] * charge[pairs14[:, 1]],
                p.vdw_rstar[ti[pairs14[:, 0]], ti[pairs14[:, 1]]],
                p.vdw_epsilon[ti[pairs14[:, 0]], ti[pairs14[:, 1]]],
            ]
        ).reshape(-1, 3)
        # periodic terms k (1 + cos(n phi - phase)): V2 (1 - cos 2 phi)/2 is n = 2, phase 180
        quartets = np.repeat(np.asarray(p.torsions, dtype=np.int64).reshape(-1, 4), 3, axis=0)
        v = np.asarray(p.torsion_v, dtype=np.float64).reshape(-1, 3)
        terms = np.column_stack(
            [
                np.tile([1.0, 2.0, 3.0], len(v)),
                np.tile([0.0, 180.0, 0.0], len(v)),
                0.5 * v.reshape(-1),
            ]
        )
        keep = terms[:, 2] != 0.0
        zeros = np.zeros(p.n_atoms)
        ff = cls(
            zeros,
            zeros,
            charge,
            exceptions=np.concatenate([excluded, pairs14]),
            exception_params=np.concatenate([np.zeros((len(excluded), 3)), exc_14]),
            torsions=quartets[keep],
            torsion_params=terms[keep],
            coulomb=p.electrostatic_prefactor,
        )
        ff._pair_form = dict(
            pair_form=PAIR_BUFFERED_14_7,
            vdw_type=ti,
            vdw_rstar=p.vdw_rstar,
            vdw_eps=p.vdw_epsilon,
            elec_buffer=p.electrostatic_buffer,
            elec_power=p.electrostatic_exponent,
        )
        return ff

    @classmethod
    def from_openmm(cls, system) -> ForceField:
        """Import an OpenMM ``System``: see :func:`torsionkit.forcefield.openmm.from_openmm`."""
        from torsionkit.forcefield.openmm import from_openmm

        return from_openmm(cls, system)

    @classmethod
    def from_openmm_xml(cls, topology, *xml_files, cutoff=None, **kwargs) -> ForceField:
        """Parametrise `topology` with OpenMM force-field files and import the result.

        See :func:`torsionkit.forcefield.openmm.from_openmm_xml`.
        """
        from torsionkit.forcefield.openmm import from_openmm_xml

        return from_openmm_xml(cls, topology, *xml_files, cutoff=cutoff, **kwargs)

    # ---------------------------------------------------------------- kernels
    def kernel_params(self) -> EnergyParams:
        """The force field as the energy kernels take it: an ``EnergyParams`` named tuple.

        Its members are documented in :mod:`torsionkit.kernels.energy.params`
        and built by :func:`torsionkit.forcefield.layout.energy_params`; it is
        built once and cached (the force field is not meant to be mutated).
        """
        if self._params is None:
            self._params = energy_params(
                sigma=self.sigma,
                epsilon=self.epsilon,
                charge=self.charge,
                exceptions=self.exceptions,
                exception_charge_prod=self.exception_charge_prod,
                exception_sigma=self.exception_sigma,
                exception_epsilon=self.exception_epsilon,
                torsions=self.torsions,
                torsion_periodicity=self.torsion_periodicity,
                torsion_phase=self.torsion_phase,
                torsion_k=self.torsion_k,
                cmap_atoms=self.cmap_atoms,
                cmap_map=self.cmap_map,
                cmap_maps=self.cmap_maps,
                coulomb=self.coulomb,
                cutoff=self.cutoff,
                switch_distance=self.switch_distance,
                reaction_field_dielectric=self.reaction_field_dielectric,
                **self._pair_form,
            )
        return self._params

    # ----------------------------------------------------------------- energy
    def _frames(self, traj_or_xyz) -> np.ndarray:
        import mdtraj as md

        if isinstance(traj_or_xyz, md.Trajectory):
            xyz = as_coordinates(traj_or_xyz.xyz, "traj.xyz")
        else:
            xyz = as_coordinates(traj_or_xyz, "traj_or_xyz")
        if xyz.ndim == 2:
            xyz = xyz[None]
        if xyz.shape[1] != self.n_atoms:
            raise InputError(
                f"traj_or_xyz has {xyz.shape[1]} atoms, the force field {self.n_atoms}"
            )
        return np.ascontiguousarray(xyz, dtype=np.float64)

    def components(self, traj_or_xyz) -> dict[str, np.ndarray]:
        """Each energy term of every frame, kJ/mol.

        Parameters
        ----------
        traj_or_xyz : mdtraj.Trajectory or array_like, shape (n_atoms, 3) or (n_frames, n_atoms, 3)
            Coordinates in nm.

        Returns
        -------
        dict
            ``lj``, ``coulomb`` (ordinary pairs), ``lj14``, ``coulomb14``
            (exceptions), ``torsion``, ``cmap``: float64 (n_frames,) each.

        Raises
        ------
        TypeError, ValueError
            If the coordinates are not numeric, finite, or of this many atoms.
        """
        xyz = self._frames(traj_or_xyz)
        terms = _energy.energy_components_frames(self.kernel_params(), xyz)
        return {name: terms[:, k].copy() for k, name in enumerate(COMPONENTS)}

    def energy(self, traj_or_xyz) -> np.ndarray:
        """Total energy of every frame, kJ/mol, float64 (n_frames,).

        Bonds and angles are not included (see the class notes), so compare
        energies between conformers of one molecule.

        Raises
        ------
        TypeError, ValueError
            If the coordinates are not numeric, finite, or of this many atoms.
        """
        xyz = self._frames(traj_or_xyz)
        return _energy.energy_components_frames(self.kernel_params(), xyz).sum(axis=1)


def exclusion_pairs(n_atoms: int, bonds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pairs 1-2 or 1-3 apart (excluded) and pairs exactly 1-4 apart, from a bond list.

    Both int64 (n, 2) with a < b, sorted. A pair that is both 1-3 and 1-4
    apart (in small rings) counts as excluded, as in OpenMM's
    ``createExceptionsFromBonds``.
    """
    bonds = np.asarray(bonds, dtype=np.int64).reshape(-1, 2)
    if bonds.size and (bonds.min() < 0 or bonds.max() >= n_atoms):
        raise InputError(f"bonds hold an atom index out of range for {n_atoms} atoms")
    # Pairs (start, end) joined by walks of one, two and three bonds, each
    # step extending the distinct pairs of the last by every bond of its end.
    ends = _distinct(np.concatenate([bonds, bonds[:, ::-1]]), n_atoms)
    first = np.searchsorted(ends[:, 0], np.arange(n_atoms + 1))

    def one_bond_on(walks):
        counts = first[walks[:, 1] + 1] - first[walks[:, 1]]
        runs = np.repeat(first[walks[:, 1]] - (np.cumsum(counts) - counts), counts)
        steps = ends[runs + np.arange(counts.sum()), 1]
        return _distinct(np.stack([np.repeat(walks[:, 0], counts), steps], axis=1), n_atoms)

    two = one_bond_on(ends)
    excluded = _distinct(np.concatenate([ends, two]), n_atoms, ordered=True)
    far = _distinct(one_bond_on(two), n_atoms, ordered=True)
    # both sorted by their codes: the 1-4 pairs are those of `far` not excluded
    near_code = n_atoms * excluded[:, 0] + excluded[:, 1]
    far_code = n_atoms * far[:, 0] + far[:, 1]
    at = np.minimum(np.searchsorted(near_code, far_code), max(near_code.size - 1, 0))
    pairs14 = far[near_code[at] != far_code] if near_code.size else far
    return excluded, pairs14


def _distinct(pairs, n_atoms, ordered=False):
    """The distinct rows (a, b), a != b, of int64 pairs (n, 2), sorted by (a, b).

    With `ordered`, each row first as (min, max). By a sort of the codes
    a * n_atoms + b: numpy's `unique` hashes int64 arrays, far slower on
    millions of pairs.
    """
    a, b = pairs[:, 0], pairs[:, 1]
    if ordered:
        a, b = np.minimum(a, b), np.maximum(a, b)
    code = np.sort((n_atoms * a + b)[a != b])
    code = code[np.concatenate([[True], code[1:] != code[:-1]])] if code.size else code
    return np.stack(np.divmod(code, n_atoms), axis=1)


def model_of(frame, molecule=None, forcefield=None):
    """The (molecule, forcefield) a job on `frame` uses: given ones checked, else built.

    A missing molecule is ``Molecule.from_trajectory(frame)``; a missing force
    field the steric model of the molecule.

    Raises
    ------
    InputError
        If the molecule or force field is for another number of atoms.
    InputTypeError
        If `forcefield` is not a ForceField.
    """
    from torsionkit.topology import Molecule

    if molecule is None:
        molecule = Molecule.from_trajectory(frame)
    elif getattr(molecule, "n_atoms", None) != frame.n_atoms:
        raise InputError(
            f"molecule has {getattr(molecule, 'n_atoms', None)} atoms but frame has {frame.n_atoms}"
        )
    if forcefield is None:
        forcefield = ForceField.steric(molecule)
    elif not isinstance(forcefield, ForceField):
        raise InputTypeError(
            f"forcefield must be a torsionkit.ForceField, got {describe(forcefield)}"
        )
    if forcefield.n_atoms != frame.n_atoms:
        raise InputError(
            f"forcefield is for {forcefield.n_atoms} atoms but frame has {frame.n_atoms}"
        )
    return molecule, forcefield
