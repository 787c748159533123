"""Force fields: the kernel-parameter layout, the steric model, OpenMM import, CMAP."""

from torsionkit.forcefield.forcefield import COMPONENTS, ONE_4PI_EPS0, ForceField, exclusion_pairs

__all__ = ["COMPONENTS", "ONE_4PI_EPS0", "ForceField", "exclusion_pairs"]
