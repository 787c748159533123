"""Clean a trajectory and tabulate its backbone torsions, streaming chunk by chunk.

Runs on the bundled AdK trajectory; writes into the current directory:
heavy.xtc (protein heavy atoms, fitted on CA), backbone.csv (phi/psi per frame)
and, if matplotlib is installed, rama.png.
"""

from pathlib import Path

import torsionkit as tk

DATA = Path(__file__).resolve().parents[1] / "data"

summary = tk.prep(
    DATA / "protein.xtc",
    "heavy.xtc",
    top=DATA / "protein.pdb",
    select="protein",
    strip_hydrogens=True,
    superpose="name CA",
    stride=2,
    chunk=20,  # five chunks of 20 frames: memory stays bounded by one chunk
)
print("prep:", summary)

# The table is taken from the original trajectory, every frame, with its own
# topology. (heavy.xtc holds the kept atoms only, so protein.pdb is not its
# topology: the same prep call with "heavy.pdb" and frames="0:1" writes theirs.)
table = tk.dihedral_table(
    DATA / "protein.xtc", "backbone.csv", top=DATA / "protein.pdb", named="phi,psi", chunk=20
)
print(
    f"dihedrals: {len(table.labels)} columns x {len(table)} frames, e.g. "
    f"{table.labels[0]} = {table.angles[0, 0]:.1f} deg in frame 0"
)

try:
    table.plot("rama.png")
    print("wrote rama.png")
except ImportError as exc:
    print(exc)
