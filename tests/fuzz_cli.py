"""A small, deterministic fuzz of the ``torsionkit`` command line.

Each case copies real bundled files into a fresh folder, damages one of them
(truncation, byte flips, duplicated or deleted lines, shifted columns, NaN or
huge coordinates, zero atoms, duplicate serials, a wrong header atom count, a
byte-order mark, an empty file, a folder, FIFO or symlink loop in its place)
or points an output at an input, and runs one command on it. The contract:

- exit 0 (the damage was harmless), or exit 2 with one error line on stderr
  (after any one-line warnings);
- never a traceback or an internal error (exit 3), never a hang;
- no file left behind on failure, and only the declared outputs on success;
- no input changed;
- every output written on success reads back, finite.

Cases run in forked children of one process that has imported torsionkit, so
a case costs a fork, not an interpreter start. ``python tests/fuzz_cli.py --n
2000`` runs a long campaign by hand and prints the counts;
``tests/test_fuzz_cli.py`` runs a few dozen cases in CI.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import hashlib
import os
import random
import shutil
import signal
import stat
import sys
import tempfile
import time
from pathlib import Path

DATA = Path(__file__).resolve().parent.parent / "data"

#: Seconds a case may run before it counts as a hang.
CASE_TIMEOUT = 60.0

# phi of the dipeptide's alanine (C-N-CA-C), rotatable
DIPEPTIDE_PHI = "4 6 8 14"


@dataclasses.dataclass
class Case:
    """One run of the command line: files to lay out, the argv, what counts as input/output."""

    name: str
    argv: list[str]
    inputs: list[str]
    outputs: list[str]
    top: str | None = None


@dataclasses.dataclass
class Outcome:
    case: Case
    kind: str  # success | clean | traceback | noisy | hang | leftover | input-changed | corrupt
    code: int | None
    stderr: str
    detail: str = ""


# ------------------------------------------------------------------ mutations


def _lines(data: bytes) -> list[bytes]:
    return data.splitlines(keepends=True)


def _atom_lines(lines: list[bytes]) -> list[int]:
    return [i for i, ln in enumerate(lines) if ln.startswith((b"ATOM", b"HETATM"))]


def _set_coordinate(line: bytes, value: str, column: int) -> bytes:
    start = 30 + 8 * column
    return line[:start] + value.rjust(8).encode()[:8] + line[start + 8 :]


def text_mutations(rng: random.Random, data: bytes) -> tuple[str, bytes]:
    """One damaged copy of a PDB file's bytes, and what was done."""
    lines = _lines(data)
    atoms = _atom_lines(lines) or [0]
    pick = rng.choice(
        [
            "truncate",
            "flip",
            "duplicate-line",
            "delete-line",
            "shift-columns",
            "nan",
            "inf",
            "huge",
            "zero-atoms",
            "duplicate-serial",
            "bom",
            "empty",
            "garbage-line",
        ]
    )
    i = rng.choice(atoms)
    if pick == "truncate":
        return pick, data[: rng.randrange(0, max(1, len(data)))]
    if pick == "flip":
        out = bytearray(data)
        for _ in range(rng.randint(1, 8)):
            k = rng.randrange(len(out))
            out[k] ^= 1 << rng.randrange(8)
        return pick, bytes(out)
    if pick == "duplicate-line":
        lines.insert(i, lines[i])
    elif pick == "delete-line":
        del lines[i]
    elif pick == "shift-columns":
        lines[i] = lines[i][:28] + b" " + lines[i][28:]
    elif pick in ("nan", "inf", "huge"):
        value = {"nan": "nan", "inf": "inf", "huge": "9.9e+30"}[pick]
        lines[i] = _set_coordinate(lines[i], value, rng.randrange(3))
    elif pick == "zero-atoms":
        lines = [ln for k, ln in enumerate(lines) if k not in set(atoms)]
    elif pick == "duplicate-serial":
        j = rng.choice(atoms)
        lines[j] = lines[j][:6] + lines[i][6:11] + lines[j][11:]
    elif pick == "bom":
        return pick, b"\xef\xbb\xbf" + data
    elif pick == "empty":
        return pick, b""
    elif pick == "garbage-line":
        lines.insert(i, bytes(rng.randrange(32, 127) for _ in range(60)) + b"\n")
    return pick, b"".join(lines)


def line_mutations(rng: random.Random, data: bytes) -> tuple[str, bytes]:
    """One damaged copy of a line-oriented file (SDF, MOL2): lines cut, doubled, garbled."""
    lines = _lines(data) or [b""]
    pick = rng.choice(
        ["truncate", "flip", "duplicate-line", "delete-line", "bom", "empty", "garbage-line",
         "huge-coordinate", "nan-coordinate"]
    )  # fmt: skip
    i = rng.randrange(len(lines))
    if pick == "truncate":
        return pick, data[: rng.randrange(0, max(1, len(data)))]
    if pick == "flip":
        out = bytearray(data)
        for _ in range(rng.randint(1, 8)):
            k = rng.randrange(max(1, len(out)))
            out[k] ^= 1 << rng.randrange(8)
        return pick, bytes(out)
    if pick == "bom":
        return pick, b"\xef\xbb\xbf" + data
    if pick == "empty":
        return pick, b""
    if pick == "duplicate-line":
        lines.insert(i, lines[i])
    elif pick == "delete-line":
        del lines[i]
    elif pick == "garbage-line":
        lines.insert(i, bytes(rng.randrange(32, 127) for _ in range(60)) + b"\n")
    else:  # an atom line of a V2000 block: x in columns 1-10
        atoms = [k for k, ln in enumerate(lines) if len(ln) > 60 and ln[:10].strip()[:1] in
                 (b"-", b"0", b"1", b"2", b"3", b"4", b"5", b"6", b"7", b"8", b"9")]  # fmt: skip
        if atoms:
            k = rng.choice(atoms)
            value = b"9.9e+30" if pick == "huge-coordinate" else b"nan"
            lines[k] = value.rjust(10) + lines[k][10:]
    return pick, b"".join(lines)


def binary_mutations(rng: random.Random, data: bytes, ext: str) -> tuple[str, bytes]:
    """One damaged copy of an XTC or DCD file's bytes."""
    pick = rng.choice(["truncate", "flip", "header-atoms", "empty"])
    if pick == "truncate":
        return pick, data[: rng.randrange(0, max(1, len(data)))]
    if pick == "flip":
        out = bytearray(data)
        for _ in range(rng.randint(1, 16)):
            k = rng.randrange(len(out))
            out[k] ^= 1 << rng.randrange(8)
        return pick, bytes(out)
    if pick == "header-atoms":
        out = bytearray(data)
        if ext == ".xtc":  # magic, then natoms, big-endian int32
            out[4:8] = (2**31 - 1).to_bytes(4, "big")
        else:  # DCD: natoms follows the title block; overwrite the int after "CORD" block 2
            at = data.find(b"CORD")
            k = data.find((4).to_bytes(4, "little"), at + 100)
            if k > 0:
                out[k + 4 : k + 8] = (2**31 - 1).to_bytes(4, "little")
        return pick, bytes(out)
    return pick, b""


# ---------------------------------------------------------------------- cases


def _base_inputs(cache: Path) -> dict[str, tuple[Path, Path | None]]:
    """Bundled inputs and a few derived formats (GRO, DCD with frames), made once."""
    import mdtraj as md

    dipeptide = DATA / "dipeptide.pdb"
    out = {
        "dipeptide.pdb": (dipeptide, None),
        "ibuprofen.pdb": (DATA / "ligands" / "ibuprofen.pdb", None),
        "solvated.xtc": (DATA / "solvated.xtc", DATA / "solvated.pdb"),
    }
    gro = cache / "dipeptide.gro"
    dcd = cache / "dipeptide.dcd"
    if not gro.exists() or not dcd.exists():
        traj = md.load(str(dipeptide))
        traj.save_gro(str(gro))
        md.join([traj] * 5).save_dcd(str(dcd))
    out["ibuprofen.sdf"] = (DATA / "ligands" / "ibuprofen.sdf", None)
    out["dipeptide.gro"] = (gro, None)
    out["dipeptide.dcd"] = (dcd, dipeptide)
    return out


def _commands(inp: str, top: str | None, rng: random.Random) -> list[tuple[str, list, list]]:
    """(name, argv, outputs) of each command on input `inp` (with `top` for trajectories)."""
    t = ["--top", top] if top else []
    tors = ["--torsion", DIPEPTIDE_PHI]
    return [
        ("torsions", ["torsions", inp, *t], []),
        ("set", ["set", inp, *t, *tors, "--angle", "60", "-o", "out.pdb"], ["out.pdb"]),
        ("dihedrals", ["dihedrals", inp, *t, "--rotatable", "-o", "out.csv"], ["out.csv"]),
        (
            "scan",
            ["scan", inp, *t, *tors, "--spacing", "60", "-o", "out.dcd", "--csv", "out.csv"],
            ["out.dcd", "out.csv"],
        ),
        (
            "sample",
            [
                *("sample", inp, *t, "-o", "out.dcd", "--steps", "200", "--stride", "50"),
                *("--seed", str(rng.randrange(100)), "--no-progress"),
            ],
            ["out.dcd"],
        ),
        ("prep", ["prep", inp, *t, "-o", "out.xtc"], ["out.xtc"]),
        (
            "conformers",
            ["conformers", inp, *t, "-o", "out.sdf", "-n", "3", "--no-progress"],
            ["out.sdf"],
        ),
    ]


#: Bad values of each command's options: (command, option, values).
BAD_ARGUMENTS = [
    ("sample", "--steps", ["0", "-1", "1e20", "100000000000000000000"]),
    ("sample", "--stride", ["0", "1e30", "99999999999999999999", "5000"]),
    ("sample", "--seed", ["-1", "x", "1.5"]),
    ("sample", "--shear", ["nan", "-1", "inf"]),
    ("sample", "--temperature", ["0", "nan", "-5", "inf"]),
    ("sample", "--step", ["0", "nan", "200"]),
    ("sample", "--frame", ["-1", "7", "1e9"]),
    ("dihedrals", "--chunk", ["0", "1e12", "1000000000000"]),
    ("dihedrals", "--stride", ["0", "-3", "1000000000000"]),
    ("dihedrals", "--frames", ["5:2", "x", "3:", "-1:4"]),
    ("scan", "--spacing", ["1e-9", "0", "7", "nan", "-15"]),
    ("scan", "--seed", ["-1"]),
    ("prep", "--chunk", ["0", "1000000000000"]),
    ("prep", "--stride", ["0", "1e30"]),
    ("prep", "--select", ["name ZZZ", "((("]),
    ("set", "--angle", ["nan", "inf", "1e400"]),
    ("set", "--torsion", ["1 2 3", "0 1 2 99999", "a b c d", "4 4 4 4"]),
    ("conformers", "-n", ["0", "-2", "1e30"]),
    ("conformers", "--rmsd", ["-0.1", "nan", "inf"]),
    ("conformers", "--window", ["-5", "nan"]),
]

#: Outputs a command cannot write: (name, how it is laid out).
BAD_OUTPUTS = ["existing-directory", "under-a-file", "missing-folder", "unknown-format"]


def _with_option(argv: list[str], option: str, value: str) -> list[str]:
    if option in argv:
        at = argv.index(option)
        return [*argv[: at + 1], value, *argv[at + 2 :]]
    return [*argv, option, value]


def generate(n: int, seed: int, cache: Path) -> list[tuple[Case, dict[str, bytes], str]]:
    """`n` cases: (case, files to write, special layout) — deterministic in `seed`."""
    rng = random.Random(seed)
    bases = _base_inputs(cache)
    names = sorted(bases)
    cases = []
    while len(cases) < n:
        base = rng.choice(names)
        src, top_src = bases[base]
        ext = "".join(src.suffixes)
        inp = "in" + ext
        files = {inp: src.read_bytes()}
        top = None
        if top_src is not None:
            top = "top.pdb"
            files[top] = top_src.read_bytes()
        cmds = _commands(inp, top, rng)
        cmd_name, argv, outputs = rng.choice(cmds)
        special = ""
        bad_options = [b for b in BAD_ARGUMENTS if b[0] == cmd_name]
        kind = rng.choices(
            ["option", "output", "same-file", "special-file", "damaged-file"],
            weights=[15 if bad_options else 0, 5 if outputs else 0, 12 if outputs else 0, 8, 60],
        )[0]
        if kind == "option":
            _, option, values = rng.choice(bad_options)
            value = rng.choice(values)
            argv = _with_option(argv, option, value)
            what = f"{option} {value}"
        elif kind == "output":
            special = rng.choice(BAD_OUTPUTS)
            old = outputs[0]
            bad = {
                "existing-directory": "adir" + Path(old).suffix,
                "under-a-file": f"{inp}/x{Path(old).suffix}",
                "missing-folder": f"nothere/x{Path(old).suffix}",
                "unknown-format": "x.rst7" if old.endswith((".xtc", ".dcd")) else "x.qqq",
            }[special]
            argv = [bad if a == old else a for a in argv]
            # a one-frame input makes a valid restart file: then it is the output
            outputs = outputs[1:] + ([bad] if bad.endswith(".rst7") else [])
            what = f"output {old} -> {bad}"
        elif kind == "same-file":
            # an output that is an input, spelled differently
            target = rng.choice([inp] + ([top] if top else []))
            spelling = rng.choice([target, f"./{target}", f"sub/../{target}", "link" + ext])
            special = ("link" if spelling.startswith("link") else "sub") + f":{target}"
            old = outputs[rng.randrange(len(outputs))]
            argv = [spelling if a == old else a for a in argv]
            outputs = [o for o in outputs if o != old]
            what = f"output {old} -> {spelling} (= {target})"
        elif kind == "special-file":
            special = rng.choice(["directory", "fifo", "symlink-loop", "missing"])
            what = special
        else:
            victim = inp if top is None or rng.random() < 0.7 else top
            if victim.endswith((".xtc", ".dcd")):
                what, files[victim] = binary_mutations(rng, files[victim], Path(victim).suffix)
            elif victim.endswith(".sdf"):
                what, files[victim] = line_mutations(rng, files[victim])
            else:
                what, files[victim] = text_mutations(rng, files[victim])
            what = f"{victim}: {what}"
        inputs = [inp] + ([top] if top else [])
        name = f"{len(cases):04d} {cmd_name} {base} {what}"
        cases.append((Case(name, argv, inputs, outputs, top), files, special))
    return cases


def _lay_out(folder: Path, files: dict[str, bytes], special: str, case: Case) -> None:
    (folder / "sub").mkdir()
    for name, data in files.items():
        (folder / name).write_bytes(data)
    inp = case.inputs[0]
    if special.startswith("link:"):
        target = special.split(":", 1)[1]
        link = next(a for a in case.argv if a.startswith("link"))
        os.symlink(target, folder / link)
    elif special == "existing-directory":
        bad = next(a for a in case.argv if a.startswith("adir"))
        (folder / bad).mkdir()
    elif special == "directory":
        (folder / inp).unlink()
        (folder / inp).mkdir()
    elif special == "fifo":
        (folder / inp).unlink()
        os.mkfifo(folder / inp)
    elif special == "symlink-loop":
        (folder / inp).unlink()
        os.symlink("loop2" + Path(inp).suffix, folder / inp)
        os.symlink(inp, folder / ("loop2" + Path(inp).suffix))
    elif special == "missing":
        (folder / inp).unlink()


# -------------------------------------------------------------------- running


def _snapshot(folder: Path) -> dict[str, str]:
    """Path -> content hash (or kind) of everything under `folder`, links not followed."""
    seen = {}
    for root, dirs, names in os.walk(folder):
        for entry in dirs + names:
            path = Path(root, entry)
            rel = str(path.relative_to(folder))
            mode = path.lstat().st_mode
            if stat.S_ISREG(mode):
                seen[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
            else:
                seen[rel] = stat.filemode(mode)
    return seen


def _child(folder: Path, argv: list[str]) -> None:
    os.chdir(folder)
    for fd, name in ((1, "stdout.txt"), (2, "stderr.txt")):
        handle = os.open(folder.parent / f"{folder.name}.{name}", os.O_WRONLY | os.O_CREAT)
        os.dup2(handle, fd)
        os.close(handle)
    sys.stdout = os.fdopen(1, "w", buffering=1)
    sys.stderr = os.fdopen(2, "w", buffering=1)
    code = 99
    try:
        from torsionkit.cli import main

        code = main(list(argv))
    except SystemExit as exc:  # argparse
        code = exc.code if isinstance(exc.code, int) else 2
    except BaseException:
        import traceback

        traceback.print_exc()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def _run_forked(folder: Path, argv: list[str], timeout: float) -> int | None:
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        _child(folder, argv)
    deadline = time.monotonic() + timeout
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return None
        time.sleep(0.01)


def _check_output(path: Path, case: Case, folder: Path) -> str:
    """'' if the output reads back (finite), else what is wrong."""
    import mdtraj as md
    import numpy as np

    if path.suffix == ".csv":
        return "" if path.stat().st_size > 0 else "empty CSV"
    if path.suffix == ".sdf":
        from rdkit import Chem

        mols = list(Chem.SDMolSupplier(str(path), removeHs=False))
        if not mols or any(m is None for m in mols):
            return "an SDF record does not read back"
        if not all(np.isfinite(m.GetConformer().GetPositions()).all() for m in mols):
            return "non-finite coordinates"
        return ""
    saved = os.dup(1)
    quiet = os.open(os.devnull, os.O_WRONLY)
    os.dup2(quiet, 1)  # mdtraj's DCD plugin prints on the C-level stdout
    try:
        top = folder / (case.top or case.inputs[0])
        if top.suffix == ".sdf":  # mdtraj reads no SDF: the topology torsionkit made of it
            from torsionkit import from_rdkit
            from torsionkit.io.molfiles import read_molecules

            top = from_rdkit(next(read_molecules(str(top))))[0].topology
            return _finite(md.load(str(path), top=top))
        if top.suffix == ".pdb" and top.read_bytes().startswith(b"\xef\xbb\xbf"):
            # mdtraj drops the first atom of a PDB that starts with a UTF-8 BOM;
            # torsionkit keeps it, so read back against the file without the mark.
            plain = folder / ".fuzz-nobom.pdb"
            plain.write_bytes(top.read_bytes()[3:])
            top = plain
        traj = md.load(str(path), top=str(top)) if path.suffix != ".pdb" else md.load(str(path))
    except Exception as exc:
        return f"does not read back: {type(exc).__name__}: {exc}"
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(quiet)
    return _finite(traj)


def _finite(traj) -> str:
    import numpy as np

    return "" if np.isfinite(traj.xyz).all() else "non-finite coordinates"


def _is_note(line: str) -> bool:
    """A one-line warning or note (compiling kernels) printed before the error."""
    return ": warning: " in line or ": note: " in line


def run_case(case: Case, files: dict[str, bytes], special: str, root: Path) -> Outcome:
    folder = root / f"case{case.name[:4]}"
    folder.mkdir()
    _lay_out(folder, files, special, case)
    before = _snapshot(folder)
    code = _run_forked(folder, case.argv, CASE_TIMEOUT)
    stderr = (root / f"{folder.name}.stderr.txt").read_text(errors="replace")
    after = _snapshot(folder)
    changed = [
        name for name in case.inputs if name in before and before.get(name) != after.get(name)
    ]
    if code is None:
        return Outcome(case, "hang", code, stderr)
    if "Traceback" in stderr or code not in (0, 2):
        return Outcome(case, "traceback", code, stderr)
    if changed:
        return Outcome(case, "input-changed", code, stderr, ", ".join(changed))
    new = sorted(set(after) - set(before) - (set(case.outputs) if code == 0 else set()))
    if new:
        return Outcome(case, "leftover", code, stderr, ", ".join(new))
    if code == 2:
        # one error line; warnings that came before it are lines of their own
        lines = [ln for ln in stderr.splitlines() if ln.strip() and not _is_note(ln)]
        if len(lines) != 1:
            return Outcome(case, "noisy", code, stderr, f"{len(lines)} lines on stderr")
        return Outcome(case, "clean", code, stderr)
    for name in case.outputs:
        if not (folder / name).exists():
            return Outcome(case, "corrupt", code, stderr, f"{name} missing after exit 0")
        problem = _check_output(folder / name, case, folder)
        if problem:
            return Outcome(case, "corrupt", code, stderr, f"{name}: {problem}")
    return Outcome(case, "success", code, stderr)


def campaign(n: int, seed: int = 0, keep: Path | None = None) -> list[Outcome]:
    """Run `n` cases; returns their outcomes in order."""
    import torsionkit.cli  # noqa: F401 - imported once, before the forks

    root = Path(tempfile.mkdtemp(prefix="tk-fuzz-", dir=keep))
    try:
        cache = root / "_inputs"
        cache.mkdir()
        return [run_case(c, f, s, root) for c, f, s in generate(n, seed, cache)]
    finally:
        if keep is None:
            shutil.rmtree(root, ignore_errors=True)


def campaign_in_fresh_process(n: int, seed: int = 0) -> list[dict]:
    """`campaign` in a new interpreter, as a list of outcome dicts.

    Forking is safe only from a process that has started no threads (numba's
    OpenMP pool aborts a forked child), so a test process that ran kernels
    must not fork the cases itself.
    """
    import json
    import subprocess

    with tempfile.TemporaryDirectory() as folder:
        report = Path(folder) / "outcomes.json"
        done = subprocess.run(
            [sys.executable, __file__, "--n", str(n), "--seed", str(seed), "--json", str(report)],
            capture_output=True, text=True, timeout=CASE_TIMEOUT * n,
        )  # fmt: skip
        if not report.exists():
            raise RuntimeError(f"the fuzz campaign did not finish:\n{done.stderr[-2000:]}")
        return json.loads(report.read_text())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200, help="number of cases")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--show", type=int, default=5, help="cases to show of each bad kind")
    parser.add_argument("--json", metavar="FILE", help="also write every outcome to FILE")
    args = parser.parse_args(argv)
    start = time.monotonic()
    outcomes = campaign(args.n, args.seed)
    if args.json:
        import json

        rows = [
            {"name": o.case.name, "kind": o.kind, "code": o.code, "detail": o.detail,
             "stderr": o.stderr}
            for o in outcomes
        ]  # fmt: skip
        Path(args.json).write_text(json.dumps(rows))
    counts = collections.Counter(o.kind for o in outcomes)
    print(f"{len(outcomes)} cases in {time.monotonic() - start:.0f} s")
    for kind in ("success", "clean", "traceback", "noisy", "hang", "leftover", "input-changed",
                 "corrupt"):  # fmt: skip
        print(f"  {kind:<14} {counts.get(kind, 0)}")
    for kind in ("traceback", "noisy", "hang", "leftover", "input-changed", "corrupt"):
        for o in [o for o in outcomes if o.kind == kind][: args.show]:
            tail = o.stderr.strip().splitlines()[-1:] or [""]
            print(f"[{kind}] {o.case.name}: exit {o.code} {o.detail} | {tail[0][:160]}")
    bad = sum(counts.get(k, 0) for k in ("traceback", "noisy", "hang", "leftover",
                                         "input-changed", "corrupt"))  # fmt: skip
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
