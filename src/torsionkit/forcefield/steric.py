"""UFF Lennard-Jones parameters per element, for the built-in steric model.

Source: A. K. Rappé, C. J. Casewit, K. S. Colwell, W. A. Goddard III and
W. M. Skiff, "UFF, a full periodic table force field for molecular mechanics
and molecular dynamics simulations", J. Am. Chem. Soc. 114, 10024-10035
(1992), Table 1: the nonbond distance x_i (Å) and well depth D_i (kcal/mol).
UFF writes E = D (-2 (x/r)^6 + (x/r)^12), i.e. a 12-6 Lennard-Jones with
sigma = x / 2^(1/6) and epsilon = D. Where UFF has several atom types per
element, their x and D agree, so one row per element suffices.
"""

from __future__ import annotations

import numpy as np

from torsionkit.constants import KCAL_TO_KJ

__all__ = ["FALLBACK", "UFF_NONBOND", "uff_sigma_epsilon"]

#: element symbol -> (x_i in Å, D_i in kcal/mol), Rappé et al. 1992, Table 1.
UFF_NONBOND = {
    "H": (2.886, 0.044), "He": (2.362, 0.056),
    "Li": (2.451, 0.025), "Be": (2.745, 0.085), "B": (4.083, 0.180), "C": (3.851, 0.105),
    "N": (3.660, 0.069), "O": (3.500, 0.060), "F": (3.364, 0.050), "Ne": (3.243, 0.042),
    "Na": (2.983, 0.030), "Mg": (3.021, 0.111), "Al": (4.499, 0.505), "Si": (4.295, 0.402),
    "P": (4.147, 0.305), "S": (4.035, 0.274), "Cl": (3.947, 0.227), "Ar": (3.868, 0.185),
    "K": (3.812, 0.035), "Ca": (3.399, 0.238), "Sc": (3.295, 0.019), "Ti": (3.175, 0.017),
    "V": (3.144, 0.016), "Cr": (3.023, 0.015), "Mn": (2.961, 0.013), "Fe": (2.912, 0.013),
    "Co": (2.872, 0.014), "Ni": (2.834, 0.015), "Cu": (3.495, 0.005), "Zn": (2.763, 0.124),
    "Ga": (4.383, 0.415), "Ge": (4.280, 0.379), "As": (4.230, 0.309), "Se": (4.205, 0.291),
    "Br": (4.189, 0.251), "Kr": (4.141, 0.220),
    "Rb": (4.114, 0.040), "Sr": (3.641, 0.235), "Y": (3.345, 0.072), "Zr": (3.124, 0.069),
    "Nb": (3.165, 0.059), "Mo": (3.052, 0.056), "Tc": (2.998, 0.048), "Ru": (2.963, 0.056),
    "Rh": (2.929, 0.053), "Pd": (2.899, 0.048), "Ag": (3.148, 0.036), "Cd": (2.848, 0.228),
    "In": (4.463, 0.599), "Sn": (4.392, 0.567), "Sb": (4.420, 0.449), "Te": (4.470, 0.398),
    "I": (4.500, 0.339), "Xe": (4.404, 0.332),
    "Cs": (4.517, 0.045), "Ba": (3.703, 0.364), "La": (3.522, 0.017),
    "Hf": (3.141, 0.072), "Ta": (3.170, 0.081), "W": (3.069, 0.067), "Re": (2.954, 0.066),
    "Os": (3.120, 0.037), "Ir": (2.840, 0.073), "Pt": (2.754, 0.080), "Au": (3.293, 0.039),
    "Hg": (2.705, 0.385), "Tl": (4.347, 0.680), "Pb": (4.297, 0.663), "Bi": (4.370, 0.518),
    "Po": (4.709, 0.325), "At": (4.750, 0.284), "Rn": (4.765, 0.248),
    "Fr": (4.900, 0.050), "Ra": (3.677, 0.404),
}  # fmt: skip

_TWO_SIXTH = 2.0 ** (1.0 / 6.0)

#: Used for atoms whose element is unknown or missing from the table (virtual
#: sites, "X" atoms of odd PDB files): carbon, so that they still cannot overlap.
FALLBACK = "C"


def uff_sigma_epsilon(symbols) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Sigma (nm) and epsilon (kJ/mol) for element symbols, and which fell back.

    Symbols are matched case-insensitively; unknown ones get carbon's
    parameters and their positions are returned in the third item.
    """
    table = {k.lower(): v for k, v in UFF_NONBOND.items()}
    sigma = np.empty(len(symbols))
    epsilon = np.empty(len(symbols))
    fell_back = []
    for n, sym in enumerate(symbols):
        key = (sym or "").strip().lower()
        if key not in table:
            fell_back.append(n)
            key = FALLBACK.lower()
        x, d = table[key]
        sigma[n] = 0.1 * x / _TWO_SIXTH
        epsilon[n] = d * KCAL_TO_KJ
    return sigma, epsilon, fell_back
