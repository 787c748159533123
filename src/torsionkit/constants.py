"""Physical constants, each defined once, in torsionkit's units (kJ, mol, nm, K, e)."""

from __future__ import annotations

__all__ = ["COULOMB_CONSTANT", "KCAL_TO_KJ", "MOLAR_GAS_CONSTANT"]

#: Molar gas constant R in kJ/(mol K) (CODATA 2018, exact); k_B T per mole is ``R * T``.
MOLAR_GAS_CONSTANT = 0.00831446261815324

#: Coulomb's constant 1/(4 pi eps0) in kJ nm/(mol e^2), OpenMM's ``ONE_4PI_EPS0``.
COULOMB_CONSTANT = 138.93545764438198

#: Thermochemical calorie: kJ per kcal.
KCAL_TO_KJ = 4.184
