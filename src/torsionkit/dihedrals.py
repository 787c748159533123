"""Per-frame tables of dihedral angles, streamed over trajectory chunks.

Columns are labelled ``phi:ALA2``, ``chi1:TRP9`` (named torsions, with the
atom definitions of ``mdtraj.compute_phi``, ``compute_psi``, ``compute_omega``
and ``compute_chi1`` ... ``compute_chi5``; ``phi:B:ALA2`` where chains are
numbered alike), by the rotatable-torsion labels of
:class:`torsionkit.Molecule`, or ``torsion:i-j-k-l`` for given quartets.
Angles are degrees in (-180, 180], computed by :func:`torsionkit.compute_dihedrals`
one chunk at a time, so the coordinates are never all in memory.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from dataclasses import dataclass, field

import mdtraj as md
import numpy as np

from torsionkit._validation import as_flag, as_quartets, describe
from torsionkit.errors import InputError, InputTypeError, MissingExtraError
from torsionkit.geometry import compute_dihedrals
from torsionkit.io.atomic import Transaction, atomic_output, check_output_path
from torsionkit.io.paths import check_outputs
from torsionkit.io.stream import iter_frames, resolve_inputs
from torsionkit.plot import require_matplotlib
from torsionkit.topology.named import NAMED_TORSIONS, find_named_torsions, named_labels

__all__ = [
    "NAMED_TORSIONS",
    "DihedralTable",
    "check_plot_path",
    "dihedral_table",
    "named_quartets",
    "plot_dihedrals",
    "require_matplotlib",
]


_OUTPUT_EXTS = (".csv", ".npz")


@dataclass
class DihedralTable:
    """Dihedral angles per frame.

    Attributes
    ----------
    labels : list of str, length T
        Column labels, unique (``phi:ALA2``).
    quartets : numpy.ndarray, int64 (T, 4)
        Zero-based atom indices of each column.
    frames : numpy.ndarray, int64 (F,)
        Index of each row's frame in the concatenated input.
    angles : numpy.ndarray, float64 (F, T)
        Degrees in (-180, 180]; NaN where a dihedral is undefined.
    """

    labels: list[str]
    quartets: np.ndarray
    frames: np.ndarray
    angles: np.ndarray
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.angles.shape[0])

    def __getitem__(self, label: str) -> np.ndarray:
        try:
            return self.angles[:, self.labels.index(label)]
        except ValueError:
            raise KeyError(
                f"no column {label!r}; columns are {', '.join(self.labels[:8])}"
                + (" ..." if len(self.labels) > 8 else "")
            ) from None

    def to_csv(self, path) -> None:
        """Write ``frame,<labels...>`` rows, atomically."""
        with atomic_output(path) as tmp, open(tmp, "w") as handle:
            _write_csv_header(handle, self.labels)
            _write_csv_rows(handle, self.frames, self.angles)

    def to_npz(self, path) -> None:
        """Write arrays ``angles``, ``frames``, ``quartets`` and ``labels``, atomically."""
        with atomic_output(path) as tmp, open(tmp, "wb") as handle:
            np.savez(
                handle,
                angles=self.angles,
                frames=self.frames,
                quartets=self.quartets,
                labels=np.array(self.labels),
            )

    def save(self, path) -> None:
        """Write the table as ``.csv`` or ``.npz``, by the extension of `path`, atomically."""
        if check_table_path(path) == ".csv":
            self.to_csv(path)
        else:
            self.to_npz(path)

    def plot(self, path) -> None:
        """See :func:`plot_dihedrals`."""
        plot_dihedrals(self, path)


def _write_csv_header(handle, labels) -> None:
    handle.write(",".join(["frame", *labels]) + "\n")


def _write_csv_rows(handle, frames, angles) -> None:
    if angles.size == 0 and len(frames) == 0:
        return
    block = np.column_stack([frames.astype(np.float64), angles])
    np.savetxt(handle, block, delimiter=",", fmt=["%d"] + ["%.4f"] * angles.shape[1])


def _unique(labels: list[str]) -> list[str]:
    """Labels made unique by #2, #3 ... suffixes (a torsion given twice, residues read alike)."""
    counts = Counter(labels)
    seen: Counter = Counter()
    out = []
    for label in labels:
        seen[label] += 1
        out.append(label if counts[label] == 1 or seen[label] == 1 else f"{label}#{seen[label]}")
    return out


def named_quartets(topology: md.Topology, names) -> tuple[np.ndarray, list[str]]:
    """Quartets and labels of named torsions, as mdtraj defines them.

    Parameters
    ----------
    topology : mdtraj.Topology
    names : str or sequence of str
        Any of phi, psi, omega, chi1 ... chi5; a string may list several,
        comma-separated.

    Returns
    -------
    quartets : numpy.ndarray, int64 (T, 4)
    labels : list of str
        ``"<name>:<residue>"``, e.g. ``phi:ALA2``, with the chain where chains
        are numbered alike (``phi:B:ALA2``).

    Raises
    ------
    ValueError
        For an unknown name, or if the topology holds none of the torsions.
    """
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    names = list(names)
    if not names:
        raise InputError("named must list at least one of " + ", ".join(NAMED_TORSIONS))
    probe = md.Trajectory(np.zeros((1, topology.n_atoms, 3), np.float32), topology)
    quartets, labels = [], []
    for name in names:
        key = str(name).lower()
        if key not in NAMED_TORSIONS:
            raise InputError(f"unknown named torsion {name!r}; known: {', '.join(NAMED_TORSIONS)}")
        indices = find_named_torsions(probe, key)
        quartets.extend(indices)
        labels.extend(named_labels(topology, key, indices))
    if not quartets:
        raise InputError(
            f"the topology ({topology.n_residues} residues) has no {', '.join(names)} torsion"
        )
    return np.asarray(quartets, dtype=np.int64).reshape(-1, 4), _unique(labels)


def _parse_torsions(torsions, n_atoms: int) -> np.ndarray:
    if isinstance(torsions, str):
        torsions = [torsions]
    if isinstance(torsions, (list, tuple)) and torsions and isinstance(torsions[0], str):
        rows = []
        for text in torsions:
            for part in text.split(","):
                fields = part.split()
                if len(fields) != 4:
                    raise InputError(f"a torsion is four atom indices 'i j k l', got {part!r}")
                try:
                    rows.append([int(f) for f in fields])
                except ValueError:
                    raise InputError(
                        f"a torsion is four integer atom indices, got {part!r}"
                    ) from None
        torsions = rows
    return as_quartets(torsions, n_atoms, "torsions")


def _rotatable(first: md.Trajectory):
    try:
        from torsionkit.topology import Molecule
    except ImportError as exc:
        raise MissingExtraError(
            "rotatable torsions need torsionkit.topology, which this installation lacks"
        ) from exc
    ts = Molecule.from_trajectory(first[0]).rotatable_torsions()
    if len(ts) == 0:
        raise InputError("the molecule has no rotatable torsion")
    return np.asarray(ts.quartets, dtype=np.int64), _unique(list(ts.labels))


def dihedral_table(
    inputs,
    output=None,
    top=None,
    named=None,
    rotatable: bool = False,
    torsions=None,
    stride: int = 1,
    frames=None,
    chunk: int = 1000,
    *,
    each: bool = False,
    client=None,
    executor=None,
    tasks_per_call: int = 1,
    progress: bool = False,
):
    """Dihedral angles of every frame of one or more trajectories, as a table.

    Give exactly one of `named`, `rotatable` or `torsions`.

    Parameters
    ----------
    inputs : path or sequence of paths
        Trajectories in any format mdtraj reads (concatenated; topologies must agree).
    output : path, optional
        ``.csv`` (header ``frame,<labels>``, rows written chunk by chunk) or
        ``.npz`` (arrays ``angles``, ``frames``, ``quartets``, ``labels``).
        Written atomically; nothing is left behind on failure.
    top : path or mdtraj.Topology, optional
        Topology for inputs without one.
    named : str or sequence of str, optional
        phi, psi, omega, chi1 ... chi5 (mdtraj's atom definitions); ``"phi,psi"``.
    rotatable : bool
        The rotatable torsions of :meth:`torsionkit.Molecule.rotatable_torsions`,
        bonds taken from the first frame read.
    torsions : array_like of int (T, 4), or str / list of str ``"i j k l"``
        Zero-based quartets.
    stride, frames, chunk
        As :func:`torsionkit.prep`.
    each : bool
        One table per input, as a batch of tasks (one per file, in input
        order) instead of one table of the concatenated inputs; `output`, if
        given, is then a pattern with ``{stem}``, ``{name}`` or ``{index}``
        (``"tables/{stem}.csv"``), one file per input, each written
        atomically by its task. A failed input does not stop the others.
    client, executor, tasks_per_call, progress
        With `each`: where the tasks run, as :func:`torsionkit.prep`.

    Returns
    -------
    DihedralTable, or BatchSummary with `each`
        Angles in degrees in (-180, 180], shape (n_frames, T). Not
        minimum-imaged: make molecules whole first (``prep --make-whole``).
        With `each`, a :class:`torsionkit.batch.BatchSummary` whose
        ``results`` are each input's DihedralTable in input order (None for
        a failed one), the same bits whatever ran them.

    Raises
    ------
    FileNotFoundError, ValueError, TypeError
        For missing or broken inputs (as :func:`torsionkit.prep`), an output
        that is neither .csv nor .npz, not exactly one torsion source, an
        unknown name, or a bad quartet; `client` or `executor` without `each`.
    """
    rotatable, each, progress = (
        as_flag(v, n) for v, n in ((rotatable, "rotatable"), (each, "each"), (progress, "progress"))
    )
    if each or client is not None or executor is not None:
        from torsionkit.batch.jobs import dihedral_tables_each

        options = dict(
            top=top,
            named=named,
            rotatable=rotatable,
            torsions=torsions,
            stride=stride,
            frames=frames,
            chunk=chunk,
        )
        return dihedral_tables_each(
            inputs,
            output,
            options,
            each=each,
            client=client,
            executor=executor,
            tasks_per_call=tasks_per_call,
            progress=progress,
        )
    t0 = time.perf_counter()
    sources = sum([named is not None, bool(rotatable), torsions is not None])
    if sources != 1:
        raise InputError("give exactly one of named, rotatable or torsions")
    ext = None
    if output is not None:
        output = os.fspath(output)
        ext = check_table_path(output)
    if named is not None and not isinstance(named, (str, list, tuple)):
        raise InputTypeError(f"named must be a string or a list of names, got {describe(named)}")
    in_paths = [inputs] if isinstance(inputs, (str, os.PathLike)) else list(inputs)
    check_outputs(
        inputs=[("input", in_paths), ("top", top if isinstance(top, (str, os.PathLike)) else None)],
        outputs=[("output", output)],
    )
    # Inputs are opened (and their topologies checked) before any output exists.
    resolved = resolve_inputs(in_paths, top)
    counter: dict = {}
    stream = iter_frames(resolved, None, stride, frames, chunk, counter)
    quartets = labels = None
    blocks, indices = [], []

    def columns_for(traj):
        topology = counter["topology"]
        if named is not None:
            return named_quartets(topology, named)
        if rotatable:
            return _rotatable(traj)
        q = _parse_torsions(torsions, topology.n_atoms)
        return q, _unique([f"torsion:{'-'.join(str(int(a)) for a in row)}" for row in q])

    def run(handle):
        nonlocal quartets, labels
        for traj, index in stream:
            if quartets is None:
                quartets, labels = columns_for(traj)
                if handle is not None:
                    _write_csv_header(handle, labels)
            angles = compute_dihedrals(traj, quartets)
            if handle is not None:
                _write_csv_rows(handle, index, angles)
            blocks.append(angles)
            indices.append(index)

    if ext == ".csv":
        with Transaction() as transaction, open(transaction.add(output), "w") as handle:
            run(handle)
            _check_rows(blocks, counter, frames, stride)
    else:
        run(None)
        _check_rows(blocks, counter, frames, stride)
    table = DihedralTable(
        labels=labels,
        quartets=quartets,
        frames=np.concatenate(indices).astype(np.int64),
        angles=np.concatenate(blocks, axis=0),
        info={"n_frames_in": counter.get("n_frames_in", 0), "n_chunks": counter.get("n_chunks", 0)},
    )
    if ext == ".npz":
        table.to_npz(output)
    table.info["seconds"] = time.perf_counter() - t0
    return table


def _check_rows(blocks, counter, frames, stride) -> None:
    if not blocks:
        raise InputError(
            f"no frame selected: frames={frames!r}, stride={stride} of "
            f"{counter.get('n_frames_in', 0)} frames"
        )


def _ramachandran_pairs(table: DihedralTable):
    phi = {lab[4:]: i for i, lab in enumerate(table.labels) if lab.startswith("phi:")}
    psi = {lab[4:]: i for i, lab in enumerate(table.labels) if lab.startswith("psi:")}
    common = [res for res in phi if res in psi]
    return [(phi[r], psi[r]) for r in common]


def plot_dihedrals(table: DihedralTable, path) -> None:
    """A Ramachandran plot (if the table has phi and psi of a residue) or histograms.

    With phi and psi columns, every (phi, psi) pair of every residue and frame
    is one point. Otherwise: one histogram per column for up to 16 columns, or
    a heat map (column x 10-degree bins) for more. Written atomically; the
    format follows the extension (png, pdf, svg ...).

    Raises
    ------
    ImportError
        If matplotlib (the ``plot`` extra) is not installed.
    """
    check_plot_path(path)
    figure_class = require_matplotlib()
    pairs = _ramachandran_pairs(table)
    bins = np.linspace(-180.0, 180.0, 37)
    if pairs:
        fig = figure_class(figsize=(5.5, 5))
        ax = fig.add_subplot()
        phi = np.concatenate([table.angles[:, i] for i, _ in pairs])
        psi = np.concatenate([table.angles[:, j] for _, j in pairs])
        ax.scatter(phi, psi, s=4, alpha=0.4, linewidths=0)
        ax.set(
            xlim=(-180, 180),
            ylim=(-180, 180),
            xlabel="phi (degrees)",
            ylabel="psi (degrees)",
            xticks=np.arange(-180, 181, 60),
            yticks=np.arange(-180, 181, 60),
            aspect="equal",
        )
        ax.axhline(0, color="0.7", lw=0.5)
        ax.axvline(0, color="0.7", lw=0.5)
        ax.set_title(f"Ramachandran plot: {len(pairs)} residues x {len(table)} frames")
    elif len(table.labels) <= 16:
        n = len(table.labels)
        ncols = min(4, n)
        nrows = -(-n // ncols)
        fig = figure_class(figsize=(3 * ncols, 2.4 * nrows), layout="constrained")
        axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False).ravel())
        for t, ax in enumerate(axes):
            if t >= n:
                ax.set_visible(False)
                continue
            values = table.angles[:, t]
            ax.hist(values[np.isfinite(values)], bins=bins)
            ax.set(xlim=(-180, 180), xticks=np.arange(-180, 181, 90), title=table.labels[t])
            ax.set_xlabel("degrees")
    else:
        counts = np.stack(
            [np.histogram(table.angles[:, t], bins=bins)[0] for t in range(len(table.labels))]
        )
        fig = figure_class(figsize=(7, min(2 + 0.12 * len(table.labels), 30)), layout="constrained")
        ax = fig.add_subplot()
        image = ax.imshow(
            counts,
            aspect="auto",
            interpolation="nearest",
            extent=(-180, 180, len(table.labels) - 0.5, -0.5),
        )
        ax.set(xlabel="degrees", ylabel="torsion", xticks=np.arange(-180, 181, 60))
        step = max(1, len(table.labels) // 40)
        ax.set_yticks(range(0, len(table.labels), step), table.labels[::step], fontsize=6)
        fig.colorbar(image, ax=ax, label="frames")
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=120, format=os.path.splitext(os.fspath(path))[1][1:] or "png")


def check_table_path(path) -> str:
    """Check a table output (.csv or .npz, its folder exists); returns the extension.

    Raises
    ------
    ValueError, FileNotFoundError
        For another extension, a folder, or a missing folder.
    """
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in _OUTPUT_EXTS:
        raise InputError(f"output {path!r} must end in .csv or .npz, got {ext or 'none'!r}")
    check_output_path(path)
    return ext


def check_plot_path(path) -> None:
    """Fail early on a plot path matplotlib cannot write (before any work is done).

    Raises
    ------
    ImportError
        If matplotlib is not installed.
    ValueError, FileNotFoundError
        For an image format matplotlib does not write, or a missing directory.
    """
    from torsionkit.plot import check_image_path

    check_image_path(path)
